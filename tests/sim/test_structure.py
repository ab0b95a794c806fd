"""The compile-cache key is the resolved configuration (elsync.sim.resolve): it changes exactly
when the compiled structure does. Every field of the scenario model (enumerated from the
pydantic model, not from a list written here) is changed in turn; the oracle is the assembled
loop itself: its right-hand side, step and recorded signals serialized as one CasADi function,
with its state, slot and signal layout."""

from __future__ import annotations

import hashlib
import subprocess
import sys
import typing
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from pydantic import BaseModel

import elsync
from elsync.errors import InputError
from elsync.plants import registry
from elsync.scenario.schema import Scenario, scheme_table
from elsync.sim.assemble import build_loop
from elsync.sim.integrate import rk4
from elsync.sim.resolve import resolve

ROOT = Path(__file__).parents[2]


def structure(spec, dt: float) -> tuple:
    """The loop as it is compiled: its RK4 step (or sampled step) and recorded signals."""
    step = spec.step if spec.step is not None else rk4(spec.rhs, spec.t, spec.X, dt)
    f = ca.Function("s", [spec.t, spec.X, spec.exo.symbol(), spec.params.symbol()],
                    [spec.rhs, step, *(e for _, e in spec.signals)])  # fmt: skip
    return (f.serialize(), spec.params.structure(), spec.exo.structure(), tuple(spec.states),
            tuple(sig for sig, _ in spec.signals), tuple(sorted(spec.streams.items())))  # fmt: skip


def _models(annotation) -> list[type[BaseModel]]:
    """The pydantic models an annotation may hold (``PlantConfig | None`` → PlantConfig)."""
    args = typing.get_args(annotation) or (annotation,)
    return [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]


def leaves(model: type[BaseModel], value: dict, sc: Scenario, prefix: str = "") -> list[tuple[str, object, object]]:
    """Every leaf field of ``model`` (recursively) with its annotation and current value; the
    schemes table through the registry's generated models."""
    out = []
    for name, field in model.model_fields.items():
        path, current = prefix + name, value.get(name)
        if name == "schemes":
            for scheme, table in current.items():
                gains = scheme_table(elsync.schemes.get(scheme)).model_fields["gains"].annotation
                out += leaves(gains, table["gains"], sc, f"{path}.{scheme}.gains.")
            continue
        nested = _models(field.annotation)
        if nested and isinstance(current, dict):
            out += leaves(nested[0], current, sc, path + ".")
        else:
            out.append((path, field.annotation, current))
    return out


def _candidates(path: str, annotation, value, sc: Scenario) -> list:
    """Other values for a field, to try in turn until one makes a valid scenario."""
    members = (annotation,) if typing.get_origin(annotation) is typing.Literal else typing.get_args(annotation)
    options = [o for a in members if typing.get_origin(a) is typing.Literal for o in typing.get_args(a) if o != value]
    if path == "dt":
        return [value / 2]
    if isinstance(value, bool):
        return [not value]
    if isinstance(value, int | float):
        return [value + 0.05 if path.endswith(("wild_probability", "zeta")) else 1.5 * value + 0.1, *options]
    if isinstance(value, list):
        return [[1.5 * v + 0.1 if not isinstance(v, list) else [1.5 * u + 0.1 for u in v] for v in value]]
    if isinstance(value, str):
        return options or [value + "-changed"]
    if value is None:
        if path == "steady_window":
            return [[1.0, sc.t_end]]
        if path == "control_model":
            return [{**sc.follower.plant.model_dump(exclude_none=True), "inertia_scale": 1.3}]
        return [[0.1 * (i + 1) for i in range(3 if path.endswith("orientation_offset") else sc.n)]]
    return options


# a switch that is only valid together with another field (on an arm)
COMPANIONS = {"noise.enabled": {"noise.follower": False},
              "disturbances.force.enabled": {"disturbances.force.bias": "per-DOF"}}  # fmt: skip


def _variant(sc0: Scenario, path: str, candidates: list) -> Scenario | None:
    for new in candidates:
        for extra in ({}, COMPANIONS.get(path, {})):
            sets = {k: [0.1] * sc0.n if v == "per-DOF" else v for k, v in extra.items()}
            try:
                return elsync.load_scenario(sc0, {path: new, **sets})
            except InputError:
                continue
    return None


def _check(base: str, scheme: str) -> tuple[list[str], list[str], list[str]]:
    sc0 = elsync.load_scenario(base, {"t_end": 10.0, "steady_window": [5.0, 10.0]})
    cfg0 = resolve(sc0, scheme)
    struct0 = structure(build_loop(cfg0), sc0.dt)
    structural, values, skipped, wrong = [], [], [], []
    for path, annotation, value in leaves(Scenario, sc0.model_dump(), sc0):
        sc1 = _variant(sc0, path, _candidates(path, annotation, value, sc0))
        if sc1 is None:
            skipped.append(path)  # no valid change of this scenario (an arm field on a ship, ...)
            continue
        cfg1 = resolve(sc1, scheme)
        struct1 = structure(build_loop(cfg1), sc1.dt)
        same_key, same_structure = cfg1 == cfg0, struct1 == struct0
        if same_key != same_structure:
            wrong.append(f"{path}: key {'same' if same_key else 'changed'}, structure "
                         f"{'same' if same_structure else 'changed'}")  # fmt: skip
        (values if same_structure else structural).append(path)
    assert not wrong, "\n".join(wrong)
    return structural, values, skipped


def test_the_key_changes_exactly_with_the_structure_ship():
    structural, values, skipped = _check("paper/nominal", "kinematic")
    # the oracle saw both kinds: the test can fail either way
    assert {"noise.enabled", "disturbances.current.enabled", "disturbances.force.enabled", "saturation.enabled",
            "wave_filter.enabled", "follower.sampled", "follower.separation", "follower.plant.damping",
            "follower.plant.inertia_scale", "control_model.inertia_scale", "leader.plant.inertia_scale", "dt",
            "leader.reference.kind"} <= set(structural)  # fmt: skip
    assert {"noise.std", "schemes.kinematic.gains.L1", "schemes.dynamic.gains.L1", "leader.controller.Kp",
            "disturbances.current.bias", "follower.x0", "t_end", "name", "leader.reference.U"} <= set(values)
    assert len(structural) + len(values) >= 60, skipped


def test_the_key_changes_exactly_with_the_structure_arm():
    structural, values, skipped = _check("robot/planar-nominal", "dynamic")
    assert {"follower.plant.payload", "follower.plant.friction_viscous", "control_model.payload",
            "control_model.singular_threshold", "leader.reference.kind", "noise.enabled",
            "disturbances.force.enabled"} <= set(structural)  # fmt: skip
    # the follower's plant is only simulated: its damped inverse is never taken
    assert {"leader.reference.radius", "schemes.dynamic.gains.Kp", "follower.x0",
            "follower.plant.singular_threshold"} <= set(values)  # fmt: skip


def test_the_key_changes_exactly_with_the_structure_large_arm(monkeypatch):
    """The same, for an arm whose clip, leader noise, friction and inertia scale are parameters
    (``SLOTTED_DOFS``; the planar arm made one, a Puma's loop is too long to build 60 times)."""
    monkeypatch.setattr(registry, "SLOTTED_DOFS", 2)
    structural, values, skipped = _check("robot/planar-nominal", "dynamic")
    assert {"follower.plant.payload", "control_model.payload", "leader.plant.inertia_scale",
            "control_model.singular_threshold", "leader.reference.kind", "leader.plant.friction_viscous",
            "disturbances.force.enabled"} <= set(structural)  # fmt: skip
    assert {"leader.reference.radius", "schemes.dynamic.gains.Kp", "follower.x0", "noise.enabled",
            "saturation.enabled", "follower.plant.friction_viscous", "follower.plant.friction_static",
            "control_model.friction_viscous", "control_model.compensate_static_friction",
            "control_model.inertia_scale", "follower.plant.inertia_scale"} <= set(values)  # fmt: skip


def test_a_full_gain_matrix_is_another_structure_than_its_diagonal():
    sc = elsync.load_scenario("paper/nominal")
    full = elsync.load_scenario(sc, {"schemes.kinematic.gains.Kp": [[20.0, 1.0, 0], [1.0, 20.0, 0], [0, 0, 20.0]]})
    assert resolve(full, "kinematic") != resolve(sc, "kinematic")
    assert structure(build_loop(resolve(full, "kinematic")), sc.dt) != structure(build_loop(resolve(sc, "kinematic")),
                                                                                sc.dt)


def _digest(ds) -> str:
    values = (np.ascontiguousarray(ds[k].values).tobytes() for k in sorted(ds.data_vars))
    return hashlib.sha256(b"".join(values)).hexdigest()


def test_a_loop_built_for_one_scenario_is_never_reused_for_another():
    """A, B, A in one process (B differs from A in structure only through a flag the old
    hand-written keys had to mirror), each equal to a fresh process's run."""
    runs = [("paper/nominal", {}), ("paper/nominal", {"follower.sampled": True}), ("paper/nominal", {})]
    here = [_digest(elsync.run(name, scheme="dynamic", t_end=5.0, **sets)) for name, sets in runs]
    code = ("import hashlib, sys, numpy as np, elsync, json; name, sets = sys.argv[1], json.loads(sys.argv[2]); "
            "ds = elsync.run(name, scheme='dynamic', t_end=5.0, **sets); "
            "print(hashlib.sha256(b''.join(np.ascontiguousarray(ds[k].values).tobytes() "
            "for k in sorted(ds.data_vars))).hexdigest())")  # fmt: skip
    import json

    fresh = [subprocess.run([sys.executable, "-c", code, name, json.dumps(sets)], capture_output=True, text=True,
                            check=True, cwd=ROOT).stdout.strip() for name, sets in runs]  # fmt: skip
    assert here == fresh
    assert here[0] == here[2] != here[1]


@pytest.mark.parametrize("scheme", ["kinematic", "dynamic"])
def test_missing_per_step_inputs_are_an_error_not_zeros(scheme):
    from elsync.sim.run import prepare

    loop, *_ = prepare(elsync.load_scenario("paper/noise", {"t_end": 1.0}), scheme, 0)
    assert set(loop.spec.streams) == {"noise.leader", "noise.follower"}
    with pytest.raises(InputError, match="no samples for noise.follower"):
        loop.spec.exo.pack_steps({"noise.leader": np.zeros((101, 3))}, 101)


def test_a_large_arms_cases_that_differ_by_clip_noise_friction_or_masses_share_one_loop_and_keep_their_numbers(
        monkeypatch):  # fmt: skip
    """An arm of ``SLOTTED_DOFS`` joints or more has its clip and its leader's noise channel
    whether they are on or not (limits ∞, noise 0 when off: ``always_built``), and its friction
    and inertia scale in slots: the Puma's nominal, noise, saturation, friction and model-error
    cases are one compiled loop per scheme; a run in such a loop has the numbers, to the last
    bit, of the same run in the loop without them, and a scaled model those of the loop built
    with its numbers up to Mq's rounding (the planar arm made such an arm: its loops are quick
    to compile)."""
    import importlib

    resolve_module = importlib.import_module("elsync.sim.resolve")  # (the package's name is the function's)
    for scheme in ("dynamic", "kinematic"):
        cases = ("nominal", "noise", "saturation", "friction", "model-error")
        keys = {resolve(elsync.load_scenario(f"robot/puma-{v}"), scheme).key for v in cases}
        assert len(keys) == 1
    assert resolve(elsync.load_scenario("robot/puma-wrist-turn"), "dynamic").followers[0].noise_leader is False
    for small in ("paper/noise", "robot/planar-noise"):  # (a ship's and a planar arm's: structure)
        nominal = small.replace("noise", "nominal")
        assert resolve(elsync.load_scenario(small), "dynamic") != resolve(elsync.load_scenario(nominal), "dynamic")
    sets = {"t_end": 3.0, "steady_window": [1.0, 3.0], "follower.x0": [0.3, 1.2]}  # (a start that saturates)
    cases = [{}, {"saturation.enabled": True, "saturation.limits": [4.0, 2.0]},
             {"follower.plant.friction_viscous": [0.5, 0.3], "follower.plant.friction_static": [0.8, 0.5],
              "control_model.friction_viscous": [0.5, 0.3], "control_model.friction_static": [0.8, 0.5],
              "control_model.compensate_static_friction": True, "control_model.friction_smoothing": 0.01},
             {"follower.plant.friction_static": [0.8, 0.5], "control_model.friction_static": [0.8, 0.5]}]  # (not
    # compensated: the model's Fs is no part of its D, Remark 2, and its slot holds 0)
    scaled = {"control_model.inertia_scale": 1.2, "follower.plant.inertia_scale": 0.9}
    off = [_digest(elsync.run("robot/planar-nominal", scheme="dynamic", seed=3, **sets, **c)) for c in cases]
    scaled_off = elsync.run("robot/planar-nominal", scheme="dynamic", seed=3, **sets, **scaled)
    monkeypatch.setattr(registry, "SLOTTED_DOFS", 2)
    sc = elsync.load_scenario("robot/planar-nominal", sets)
    assert resolve_module.always_built(sc) == (True, True) and registry.SLOTS in resolve(sc).followers[0].plant
    assert resolve(elsync.load_scenario(sc, scaled), "dynamic") == resolve(sc, "dynamic")
    on = [_digest(elsync.run("robot/planar-nominal", scheme="dynamic", seed=3, **sets, **c)) for c in cases]
    assert on == off and len(set(on)) == 4
    scaled_on = elsync.run("robot/planar-nominal", scheme="dynamic", seed=3, **sets, **scaled)
    nominal = elsync.run("robot/planar-nominal", scheme="dynamic", seed=3, **sets)
    for name in ("follower_joints", "tau", "e_hat"):
        np.testing.assert_allclose(scaled_on[name], scaled_off[name], rtol=1e-9, atol=1e-12)
        assert np.abs(scaled_on[name] - nominal[name]).max() > 1e-6  # (the scales are not ignored)
    # off, nothing is clipped however large the force (a finite default would clip a fast arm's)
    limits = resolve_module.loop_values(sc, "dynamic")["saturation.limits"]
    assert np.all(np.asarray(limits) == np.inf)


def test_a_leader_of_your_own_gets_no_noise_channel_it_may_not_fit(tmp_path, monkeypatch):
    """A plant of your own's pose size is not known from its table (a quaternion arm's has 7
    components, the noise's amplitude 6): no leader-noise channel is built for it when noise is
    off."""
    (tmp_path / "my_quaternion_arm.py").write_text(
        "from elsync.plants.arm import puma560\n\ndef arm():\n    return puma560(orientation='quaternion')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    own = "my_quaternion_arm:arm"
    sc = elsync.load_scenario("robot/puma-nominal", {"leader.plant": own, "follower.plant": own,
                                                     "control_model": own})  # fmt: skip
    import importlib

    assert importlib.import_module("elsync.sim.resolve").always_built(sc) == (True, False)
    assert resolve(sc, "dynamic").followers[0].noise_leader is False
