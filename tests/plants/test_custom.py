"""The public plant API: a scenario names a plant of the user's own by import path."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import elsync
from elsync.errors import InputError
from elsync.sim.cf import per_dof

ROOT = Path(__file__).parents[2]
EXAMPLES = ROOT / "examples"


@pytest.fixture
def on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))


@pytest.mark.parametrize(("model", "message"), [
    ("nope_module_xyz:fn", r"'follower.plant.model': cannot import 'nope_module_xyz' for the plant"),
    ("custom_plant:nope", r"'follower.plant.model': 'custom_plant' has no callable 'nope'"),
    ("custom_plant", r"'follower.plant.model': must be one of cybership2, planar2, puma560, urdf, or the import"),
    ("custom_plant:SCENARIO", r"has no callable 'SCENARIO'"),
])  # fmt: skip
def test_a_bad_import_path_is_one_sentence_naming_the_field(on_path, model, message):
    with pytest.raises(InputError, match=message):
        elsync.load_scenario("paper/nominal", {"follower.plant": model})


def test_bad_options_and_a_wrong_return_are_refused(on_path, tmp_path, monkeypatch):
    with pytest.raises(InputError, match=r"custom_plant:pan_tilt\(\{\"bogus\": 1\}\) failed: TypeError"):
        elsync.load_scenario("paper/nominal", {"follower.plant": {"model": "custom_plant:pan_tilt",
                                                                    "options": {"bogus": 1}}})  # fmt: skip
    (tmp_path / "notaplant.py").write_text("def make():\n    return 42\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(InputError, match="notaplant:make must return an elsync.plants.ELPlant, got int"):
        elsync.load_scenario("paper/nominal", {"follower.plant": "notaplant:make"})
    with pytest.raises(InputError, match="'follower.plant.options': for a plant of your own"):
        elsync.load_scenario("paper/nominal", {"follower.plant.options": {"a": 1}})


def test_a_ship_scenario_refuses_a_plant_of_other_dimension(on_path):
    with pytest.raises(InputError, match=r"^scenario field 'follower.plant': the plants must have the same number "
                                         r"of DOFs; follower.plant has 2, the others 3"):  # fmt: skip
        elsync.load_scenario("paper/nominal", {"follower.plant": "custom_plant:pan_tilt"})
    # the odd one out named, not the first entry (followers.2 was blamed on followers.0)
    ships = [{"name": n, "x0": [-1.5, y, 0.0]} for n, y in (("a", -1.0), ("b", 1.0))]
    with pytest.raises(InputError, match=r"^scenario field 'followers.2.plant': .*followers.2.plant has 2"):
        elsync.load_scenario("paper/nominal", {"followers": [*ships, {"name": "c", "x0": [0.0, 0.0],
                                                                      "plant": "custom_plant:pan_tilt"}]})  # fmt: skip


def test_the_example_plant_runs_both_schemes_outside_the_repository(tmp_path):
    """examples/custom_plant.py from another folder: the pan-tilt head satisfies P1-P3, and both
    schemes hold it near the leader's angles; the control model's lighter camera leaves the
    tilt a standing error of about its gravity torque error over the stiffness."""
    env = {**os.environ, "PYTHONPATH": ""}
    out = subprocess.run([sys.executable, str(EXAMPLES / "custom_plant.py")], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "properties P1-P3 hold" in out.stdout
    regions = dict(re.findall(r"^  (\w+)\s+error region (\S+) rad", out.stdout, re.M))
    assert set(regions) == {"kinematic", "dynamic"}
    gravity_error = 0.1 * 9.81 * 0.05 / 4.0  # Δm g l / Kp [rad]
    for r in regions.values():
        assert 0.3 * gravity_error < float(r) < 3 * gravity_error


def test_a_station_needs_a_heading_on_every_follower(on_path):
    pan_tilt = {"leader.plant": "custom_plant:pan_tilt", "leader.reference.kind": "hold", "leader.x0": [0.0, 0.0],
                "follower.plant": "custom_plant:pan_tilt", "control_model": {"model": "custom_plant:pan_tilt"},
                "leader.controller": {"Kp": 1.0, "Kd": 1.0}}  # fmt: skip
    gains = {"schemes.kinematic.gains": {k: 1.0 for k in ("L1", "L2", "lam", "Kp", "Kd")},
             "schemes.dynamic.gains": {k: 1.0 for k in ("L1", "L2", "lam", "Kp", "Kd")}}  # fmt: skip
    with pytest.raises(InputError, match="'followers.1.separation': a lateral station needs a heading"):
        elsync.load_scenario("paper/nominal", {**pan_tilt, **gains, "followers": [
            {"name": "a", "x0": [0.0, 0.0]}, {"name": "b", "x0": [0.1, 0.0], "separation": 0.5}]})  # fmt: skip


def test_a_scenario_with_options_that_are_not_bare_keys_reads_back(tmp_path, monkeypatch):
    """A run carries its scenario as TOML: an option named "max speed" or "a.b" was written bare,
    and the file did not parse (or read as a nested table)."""
    import tomllib

    (tmp_path / "anyship.py").write_text("from elsync.plants.vessel import cybership2\n\n\n"
                                         "def make(**options):\n    return cybership2()\n")  # fmt: skip
    monkeypatch.syspath_prepend(str(tmp_path))
    options = {"max speed": 1.0, "a.b": "x", "plain_key-1": 2}
    sc = elsync.load_scenario("paper/nominal", {"follower.plant": {"model": "anyship:make", "options": options}})
    assert tomllib.loads(sc.to_toml())["follower"]["plant"]["options"] == options
    (tmp_path / "s.toml").write_text(sc.to_toml())
    assert elsync.load_scenario(tmp_path / "s.toml").data() == sc.data()


def test_a_plant_s_figures_label_its_dofs_in_their_own_units(on_path, tmp_path, monkeypatch):
    """A pan-tilt head's joints are angles: its path's axes and its tracking error in rad (they
    said "q1 [m]" for every plant that is not a ship)."""
    import custom_plant

    from elsync.report.figures import leader_figure, trajectory_figure

    (tmp_path / "s.toml").write_text(custom_plant.SCENARIO)
    ds = elsync.run(str(tmp_path / "s.toml"), scheme="kinematic", t_end=1.0, steady_window=[0.5, 1.0])
    fig = trajectory_figure({"k": ds})
    names = [str(d) for d in ds.dof.values]
    assert (fig.axes[0].get_xlabel(), fig.axes[0].get_ylabel()) == (f"{names[0]} [rad]", f"{names[1]} [rad]")
    captured = {}
    monkeypatch.setattr("elsync.report.figures.save_figure", lambda fig, path: captured.setdefault("fig", fig))
    leader_figure(ds, "unused.png")
    path_ax, err_ax = captured["fig"].axes
    assert path_ax.get_xlabel() == f"{names[0]} [rad]" and err_ax.get_ylabel() == "tracking error [rad]"
    shown = elsync.plot.errors(ds, degrees=True).axes[0]  # (in degrees, labelled so: it said [rad])
    e = (per_dof(ds, "follower_position") - per_dof(ds, "coordination_target")).sel(dof=names[0])
    np.testing.assert_allclose(shown.get_lines()[0].get_ydata(), np.degrees(e.values))
    assert "rad" not in shown.get_ylabel() and "°" in shown.get_ylabel(), shown.get_ylabel()


def test_check_says_where_a_plant_of_your_own_breaks_the_theorems_assumptions(on_path, tmp_path, monkeypatch):
    """`elsync check` samples P1–P3 of a plant of the user's own: a control model whose C is zero
    while its M depends on the configuration (Ṁ − 2C not skew) passed every gain condition, exit
    0, without a word; the example's own head holds them."""
    import custom_plant
    from typer.testing import CliRunner

    from elsync.cli import app

    (tmp_path / "nocoriolis.py").write_text(
        "import casadi as ca\nfrom custom_plant import pan_tilt\nfrom elsync.plants import ELPlant\n\n\n"
        "def make():\n    p = pan_tilt()\n    x, xd = ca.SX.sym('x', 2), ca.SX.sym('xd', 2)\n"
        "    f = {k: ca.Function(k, a, [getattr(p, k)(*a)]) for k, a in (('M', [x]), ('D', [x, xd]), ('g', [x]),"
        " ('J', [x]))}\n"
        "    return ELPlant('nocoriolis', C=ca.Function('C', [x, xd], [ca.SX.zeros(2, 2)]), christoffel=False,"
        " signals=p.signals, envelope=p.envelope, **f)\n")  # fmt: skip
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "s.toml").write_text(custom_plant.SCENARIO)
    runner = CliRunner()
    good = runner.invoke(app, ["check", str(tmp_path / "s.toml"), "--scheme", "kinematic", "--samples", "20"])
    said = " ".join(good.output.split())
    assert "control_model custom_plant:pan_tilt: the theorems' assumptions on 20 states: P1–P3 and Assumption 1 " \
           "hold" in said, said  # fmt: skip
    bad = runner.invoke(app, ["check", str(tmp_path / "s.toml"), "--scheme", "kinematic", "--samples", "20",
                              "--set", 'control_model={model="nocoriolis:make"}'])  # fmt: skip
    said = " ".join(bad.output.split())
    assert bad.exit_code == 1 and "control_model nocoriolis:make: the theorems' assumptions on 20 states: FAIL: P2 " \
           "skew" in said, said  # fmt: skip
    # a [[followers]] entry's own control model, by its entry's name
    (tmp_path / "one.toml").write_text(f'extends = "{tmp_path / "s.toml"}"\n[[followers]]\nname = "head"\n'
                                       'x0 = [0.3, -0.2]\ncontrol_model = {model = "nocoriolis:make"}\n')  # fmt: skip
    entry = runner.invoke(app, ["check", str(tmp_path / "one.toml"), "--scheme", "kinematic", "--samples", "20"])
    said = " ".join(entry.output.split())
    assert entry.exit_code == 1 and "followers.0.control_model nocoriolis:make: the theorems' assumptions on 20 " \
           "states: FAIL: P2 skew" in said, said  # fmt: skip


def test_a_nan_in_a_plant_fails_its_properties_and_a_bad_envelope_is_refused():
    """check_properties compared NaN with its worst so far and kept the number: a plant whose D
    is NaN passed Assumption 1 (and one whose C is NaN P2 and the Coriolis vector); an envelope
    with a NaN bound sampled NaN states, one with x_high < x_low failed in numpy."""
    import casadi as ca

    from elsync.plants import ELPlant, Envelope, check_properties

    def plant(**kw):
        return ELPlant.from_expressions("toy", 2, M=lambda q: ca.SX.eye(2), C=lambda q, qd: ca.SX.zeros(2, 2), **kw)

    assert all(r.holds for r in check_properties(plant(), samples=5).results if r.applies)
    bad = {r.name: r for r in check_properties(plant(D=lambda q, qd: ca.SX.eye(2) * np.nan), samples=5).results}
    assert not bad["Assumption 1"].holds and np.isnan(bad["Assumption 1"].value)
    bad = {r.name: r for r in check_properties(ELPlant.from_expressions(
        "toy", 2, M=lambda q: ca.SX.eye(2), C=lambda q, qd: ca.SX.eye(2) * (q[0] + np.nan)), samples=5).results}
    assert not bad["P2 skew"].holds and not bad["Coriolis vector"].holds
    # a g NaN over half the envelope (its run failed at t = 0, "tau became non-finite"; every property held)
    half = {r.name: r for r in check_properties(plant(g=lambda q: ca.vertcat(ca.sqrt(q[0]), 0)), samples=20).results}
    assert not half["g finite"].holds and 3 <= half["g finite"].value <= 17 and half["g finite"].worst_x[0] < 0
    assert all(r.holds for n, r in half.items() if n != "g finite")
    for envelope, said in ((Envelope((0.0, np.nan), (1.0, 1.0), (1.0, 1.0)), "envelope.x_low must be 2 finite"),
                           (Envelope((0.0, 0.0), (1.0, -1.0), (1.0, 1.0)), "envelope.x_high must be ≥ x_low"),
                           (Envelope((0.0,), (1.0,), (1.0,)), "envelope.x_low must be 2 finite numbers, one per DOF"),
                           (Envelope((0.0, 0.0), (1.0, 1.0), (1.0, -1.0)), "envelope.xdot_max must be ≥ 0"),
                           ((0, 1), "envelope must be an elsync.plants.Envelope, got a tuple"),
                           ([], "envelope must be an elsync.plants.Envelope, got a list"),  # (was: the default)
                           (Envelope((-1e308, 0.0), (1e308, 1.0), (1.0, 1.0)), "the ranges must be finite")):
        with pytest.raises(InputError, match=re.escape(said)):
            plant(envelope=envelope)
    for n in (0, 2.0, -1):  # (numpy's "zero-size array", CasADi's assertion and NotImplementedError)
        with pytest.raises(InputError, match=r"from_expressions: n must be the plant's number of DOFs"):
            ELPlant.from_expressions("toy", n, M=lambda q: ca.SX.eye(2), C=lambda q, qd: ca.SX.zeros(2, 2))
    with pytest.raises(InputError, match="signals must be an elsync.plants.SignalInfo, got a list"):
        plant(signals=[])  # (was: the default names, without a word)
    with pytest.raises(InputError, match="check_properties: seed must be a whole number from 0 to 2\\^63 - 1, got -1"):
        check_properties(plant(), seed=-1)
