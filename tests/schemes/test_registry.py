"""The public scheme API: the registry, the contract check, the generated gains tables, and a
scheme defined outside the package running everywhere a packaged one does."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import elsync
from elsync import schemes
from elsync.errors import InputError
from elsync.schemes import Scheme, SchemeOutput, certainty_equivalence
from elsync.sim.cf import per_dof

ROOT = Path(__file__).parents[2]


class Tracker(Scheme):
    """A first-order filter of the measured leader position (test double)."""

    name = "tracker_test"
    state_names = ("yf",)
    matrix_gains = ("lam", "Kp", "Kd")
    scalar_gains = ("omega",)
    scalar_defaults = {"omega": 4.0}

    def initial_state(self, y_leader0, x0, xdot0):
        return {"yf": y_leader0}

    def evaluate(self, model, g, y_leader, x, xdot, states, at=None, **kw):
        yf = states["yf"]
        v = g.omega * (y_leader - yf)
        return SchemeOutput(certainty_equivalence(model, g, y_leader, x, xdot, v, 0 * v, at), {"yf": v}, yf, v)


@pytest.fixture
def tracker():
    scheme = schemes.register(Tracker())
    yield scheme
    schemes.unregister(scheme.name)


def _gains() -> dict:
    return {"schemes.tracker_test.gains": {"lam": 1.0, "Kp": 20.0, "Kd": 20.0}}


def test_packaged_schemes_are_registered_with_their_declarations():
    assert schemes.names()[:2] == ("kinematic", "dynamic")
    assert set(schemes.names()) >= {"kinematic", "dynamic", "highgain", "derivative", "difference"}
    assert schemes.get("difference").discrete and not schemes.get("kinematic").discrete
    assert schemes.declares_conditions(schemes.get("dynamic")) and not schemes.declares_conditions(
        schemes.get("highgain"))  # fmt: skip
    with pytest.raises(InputError, match="scheme must be one of kinematic, dynamic, .*got 'nope'"):
        schemes.get("nope")


def test_a_registered_scheme_gets_a_gains_table_from_its_declarations(tracker):
    sc = elsync.load_scenario("paper/nominal", _gains())
    assert sc.schemes.tracker_test.gains.omega == 4.0  # the declared default
    assert set(sc.gains("tracker_test")) == {"lam", "Kp", "Kd", "omega"}
    with pytest.raises(InputError, match=r"'schemes.tracker_test.gains.Kd' is required"):
        elsync.load_scenario("paper/nominal", {"schemes.tracker_test.gains": {"lam": 1.0, "Kp": 1.0}})
    with pytest.raises(InputError, match=r"'schemes.tracker_test.gains.omega': Input should be greater than 0"):
        elsync.load_scenario("paper/nominal", {"schemes.tracker_test.gains": {"lam": 1, "Kp": 1, "Kd": 1, "omega": -1}})
    with pytest.raises(InputError, match=r"schemes.tracker_test.gains.Kp must be positive definite"):
        elsync.load_scenario("paper/nominal", {"schemes.tracker_test.gains": {"lam": 1, "Kp": -1, "Kd": 1}})
    # the dumped scenario (stored in every result) reads back
    assert elsync.load_scenario(sc, {}).schemes.tracker_test == sc.schemes.tracker_test
    text = sc.to_toml()
    assert "[schemes.tracker_test.gains]" in text


def test_an_unregistered_scheme_table_is_refused_by_name():
    with pytest.raises(InputError, match=r"'schemes.tracker_test': not a registered scheme \(known: kinematic"):
        elsync.load_scenario("paper/nominal", _gains())


def test_a_registered_scheme_runs_like_a_packaged_one(tracker):
    sc = elsync.load_scenario("paper/nominal", {**_gains(), "t_end": 30.0})
    ds = elsync.run(sc, scheme="tracker_test")
    # the scheme's state is recorded, and its estimate is the filtered measurement: yf(0) = y(0)
    assert np.allclose(ds.yf[0], per_dof(ds, "leader_position_measured")[0])
    m = elsync.run_metrics(sc, scheme="tracker_test")
    assert np.isfinite(m["coordination_error_region"]) and m["scheme"] == "tracker_test"
    from elsync.analysis.conditions import check_with_bound
    from elsync.deploy import Follower

    assert check_with_bound(sc, "tracker_test") == (None, None)  # declares no conditions
    f = Follower(sc, "tracker_test")
    tau = f.step(0.0, np.zeros(3), np.asarray(sc.follower.x0), np.zeros(3))
    assert np.asarray(tau).shape == (3,)


@pytest.mark.parametrize(("change", "message"), [
    ({"name": "Bad Name"}, "name must be lower case"),
    ({"state_names": ()}, "state_names is empty"),
    ({"state_names": ("yf", "yf")}, "names a state or gain twice"),
    ({"scalar_gains": ("lam",)}, "declared both matrix and scalar"),
    ({"scalar_defaults": {"eps": 1.0}}, r"scalar_defaults for undeclared scalar gains: \['eps'\]"),
    ({"state_names": ("yf", "extra")}, r"initial_state must give every state of \('yf', 'extra'\)"),
])  # fmt: skip
def test_the_contract_check_names_what_is_wrong(change, message):
    broken = type("Broken", (Tracker,), change)()
    with pytest.raises(InputError, match=message):
        schemes.register(broken)
    assert broken.name not in schemes.names()


def test_wrong_sizes_and_exceptions_are_caught_at_registration():
    class Short(Tracker):
        name = "short_test"

        def evaluate(self, model, g, y_leader, x, xdot, states, at=None, **kw):
            out = super().evaluate(model, g, y_leader, x, xdot, states, at)
            return SchemeOutput(out.tau[:2], out.state_dot, out.leader_position_estimate, out.leader_velocity_estimate)

    class Row(Tracker):  # (a row of the right count passed, then failed in the controller's products)
        name = "row_test"

        def evaluate(self, model, g, y_leader, x, xdot, states, at=None, **kw):
            out = super().evaluate(model, g, y_leader, x, xdot, states, at)
            return SchemeOutput(out.tau.T, out.state_dot, out.leader_position_estimate, out.leader_velocity_estimate)

    class Raises(Tracker):
        name = "raises_test"

        def evaluate(self, model, g, y_leader, x, xdot, states, at=None, **kw):
            return {}["missing"]

    class Undeclared(Tracker):
        name = "undeclared_test"

        def evaluate(self, model, g, y_leader, x, xdot, states, at=None, **kw):
            assert getattr(g, "w", None) is None and not hasattr(g, "w")  # (getattr's default still works)
            return g.w

    with pytest.raises(InputError, match=r"'short_test': tau has shape 2×1, expected a column of 3 \(n×1\)"):
        schemes.register(Short())
    with pytest.raises(InputError, match=r"'row_test': tau has shape 1×3, expected a column of 3"):
        schemes.register(Row())
    with pytest.raises(InputError, match="'raises_test': evaluating it on a symbolic 3-DOF ship failed: KeyError"):
        schemes.register(Raises())
    with pytest.raises(InputError, match=r"^scheme 'undeclared_test' reads the gain 'w', which it does not declare "
                                         r"\(its matrix_gains and scalar_gains: Kd, Kp, lam, omega\)$"):  # fmt: skip
        schemes.register(Undeclared())
    with pytest.raises(InputError, match="subclass of elsync.schemes.Scheme"):
        schemes.register(object())
    with pytest.raises(InputError, match="already registered"):
        schemes.register(type("Kin", (Tracker,), {"name": "kinematic"})())


def test_a_scheme_s_gains_copy_and_pickle_as_a_namespace_of_its_gains():
    """A scheme may copy its gains to change one (a wrapper scheme halving Kp): copy, deepcopy
    and pickle keep them and the scheme's name; vars() holds the gains alone."""
    import copy
    import pickle

    from elsync.schemes import SchemeGains

    g = SchemeGains("s", Kp=1.0, w=2.0)
    for h in (copy.copy(g), copy.deepcopy(g), pickle.loads(pickle.dumps(g))):
        assert vars(h) == {"Kp": 1.0, "w": 2.0}
        with pytest.raises(InputError, match="scheme 's' reads the gain 'x'"):
            _ = h.x

    class Halved(Tracker):
        name = "halved_test"

        def evaluate(self, model, g, y_leader, x, xdot, states, at=None, **kw):
            h = copy.copy(g)
            h.Kp = 0.5 * g.Kp
            return super().evaluate(model, h, y_leader, x, xdot, states, at)

    schemes.register(Halved())
    schemes.unregister("halved_test")


def test_a_scheme_written_for_another_number_of_dofs_is_named_where_it_fails():
    """A scheme that passes registration on the 3-DOF ship but hard-codes three components fails
    on a 2-DOF arm: in one sentence naming it and the plant, not CasADi's RuntimeError."""

    class Three(Tracker):
        name = "three_test"

        def evaluate(self, model, g, y_leader, x, xdot, states, at=None, **kw):
            out = super().evaluate(model, g, y_leader, x, xdot, states, at)
            return SchemeOutput(out.tau, {"yf": out.state_dot["yf"] * ca.DM([1.0, 1.0, 0.5])},
                                out.leader_position_estimate, out.leader_velocity_estimate)  # fmt: skip

    schemes.register(Three())
    try:
        with pytest.raises(InputError, match=r"^scheme 'three_test': its evaluate\(\) failed on this 2-DOF plant "
                                             r"\(planar2\): Dimension mismatch"):  # fmt: skip
            elsync.run("robot/planar-nominal", scheme="three_test", t_end=0.1, steady_window=[0.05, 0.1],
                       **{"schemes.three_test.gains": {"lam": 1.0, "Kp": 20.0, "Kd": 20.0}})  # fmt: skip
    finally:
        schemes.unregister("three_test")


def test_the_example_scheme_runs_outside_the_repository(tmp_path):
    """examples/custom_scheme.py from another folder: Levant's exact differentiator gives the
    coordination law the leader's true velocity and acceleration once converged, so its nominal
    error region is far below the kinematic scheme's quasi-static standing error."""
    env = {**os.environ, "PYTHONPATH": ""}
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "custom_scheme.py")], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr
    regions = {(scen, s): float(r) for scen, block in re.findall(r"^(\S+/\S+)  \(.*?\n((?:  .*\n)+)", out.stdout, re.M)
               for s, r in re.findall(r"^  (\w+)\s+region (\S+) m", block, re.M)}  # fmt: skip
    assert len(regions) == 9
    for scen in ("paper/nominal", "robot/planar-nominal"):
        assert regions[(scen, "levant")] < 0.01 * regions[(scen, "kinematic")]


def test_a_plugin_module_reaches_the_command_line(tmp_path):
    """ELSYNC_PLUGINS imports a module that registers a scheme, in the CLI's own process."""
    (tmp_path / "myplugin.py").write_text(
        "from elsync import schemes\nfrom tests.schemes.test_registry import Tracker\nschemes.register(Tracker())\n")
    env = {**os.environ, "ELSYNC_PLUGINS": "myplugin", "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    sets = [a for k in ("lam", "Kp", "Kd") for a in ("--set", f"schemes.tracker_test.gains.{k}=20")]
    out = subprocess.run([sys.executable, "-m", "elsync.cli", "check", "paper/nominal", "--scheme", "tracker_test",
                          *sets], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    assert "declares no conditions" in out.stdout
    env["ELSYNC_PLUGINS"] = "not_a_module_anywhere"
    out = subprocess.run([sys.executable, "-m", "elsync.cli", "run", "paper/nominal", "--out", str(tmp_path / "r")],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert out.returncode != 0 and "ELSYNC_PLUGINS: cannot import 'not_a_module_anywhere'" in " ".join(
        (out.stdout + out.stderr).split())  # (the console wraps long lines)
    # a plugin whose scheme register() refuses: the module named, not "scenario field 'schemes'"
    (tmp_path / "badplugin.py").write_text("from elsync import schemes\nfrom tests.schemes.test_registry import "
                                           "Tracker\nschemes.register(type('B', (Tracker,), {'name': 'b_test', "
                                           "'scalar_gains': (), 'scalar_defaults': {}})())\n")  # fmt: skip
    env["ELSYNC_PLUGINS"] = "badplugin"
    out = subprocess.run([sys.executable, "-m", "elsync.cli", "run", "paper/nominal", "--out", str(tmp_path / "r")],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    said = " ".join((out.stdout + out.stderr).split())
    assert out.returncode == 2 and "error: ELSYNC_PLUGINS: 'badplugin': scheme 'b_test' reads the gain 'omega'" in said


def test_a_plugin_that_fails_is_said_at_every_use_not_the_first_only(tmp_path):
    """The registry is read once a process: a failing ELSYNC_PLUGINS module refused the first
    scenario, and every later one loaded without it, without a word."""
    code = ("import elsync\nfor i in range(2):\n    try:\n        elsync.load_scenario('paper/nominal')\n"
            "        print(i, 'loaded')\n    except elsync.errors.InputError as e:\n        print(i, e)\n")  # fmt: skip
    env = {**os.environ, "ELSYNC_PLUGINS": "not_a_module_anywhere"}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=120)  # fmt: skip
    lines = out.stdout.splitlines()
    assert len(lines) == 2 and all("ELSYNC_PLUGINS: cannot import 'not_a_module_anywhere'" in x for x in lines), out


def test_the_baselines_use_only_the_public_api():
    src = (ROOT / "src" / "elsync" / "observers" / "baselines.py").read_text()
    imports = set(re.findall(r"^from (\S+) import", src, re.M))
    assert imports <= {"__future__", "elsync.observers.common", "elsync.plants.base"}
    assert all(isinstance(schemes.get(n), Scheme) for n in ("highgain", "derivative", "difference"))
    assert ca.SX  # (casadi is what a scheme's expressions are made of)


def test_a_scheme_is_its_expressions_not_only_its_source():
    """Two objects of one class with another constructor argument are two loops (else the
    second would run the first one's compiled code)."""
    from elsync.sim.resolve import resolve

    class Scaled(Tracker):
        name = "scaled_test"

        def __init__(self, alpha: float) -> None:
            self.alpha = alpha

        def evaluate(self, model, g, y_leader, x, xdot, states, at=None, **kw):
            v = self.alpha * (y_leader - states["yf"])
            return SchemeOutput(certainty_equivalence(model, g, y_leader, x, xdot, v, 0 * v, at), {"yf": v},
                                states["yf"], v)  # fmt: skip

    sc_gains = {"schemes.scaled_test.gains": {"lam": 1.0, "Kp": 20.0, "Kd": 20.0}}
    try:
        schemes.register(Scaled(1.0))
        sc = elsync.load_scenario("paper/nominal", sc_gains)
        first = resolve(sc, "scaled_test")
        assert resolve(sc, "scaled_test") == first
        schemes.register(Scaled(50.0), replace=True)
        sc = elsync.load_scenario("paper/nominal", sc_gains)
        assert resolve(sc, "scaled_test") != first
    finally:
        schemes.unregister("scaled_test")


def test_a_plugin_module_that_raises_is_named_at_every_use(tmp_path):
    """A plugin module raising other than ImportError (a bug of its own, a SyntaxError) was a
    bare "error: RuntimeError: plugin boom", and every later use went on without the plugins."""
    (tmp_path / "boomplug.py").write_text('raise RuntimeError("plugin boom")\n')
    (tmp_path / "typoplug.py").write_text("def (:\n")
    code = ("import elsync\nfor i in range(2):\n    try:\n        elsync.schemes.names()\n"
            "        print(i, 'loaded')\n    except elsync.errors.InputError as e:\n        print(i, e)\n")  # fmt: skip
    for module, says in (("boomplug", "ELSYNC_PLUGINS: importing 'boomplug' raised RuntimeError: plugin boom"),
                         ("typoplug", "ELSYNC_PLUGINS: importing 'typoplug' raised SyntaxError")):  # fmt: skip
        env = {**os.environ, "ELSYNC_PLUGINS": module, "PYTHONPATH": str(tmp_path)}
        out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                             timeout=120)  # fmt: skip
        lines = out.stdout.splitlines()
        assert len(lines) == 2 and all(says in x for x in lines), out
