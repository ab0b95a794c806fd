"""A compiled coordination loop runs its leader in a pass of its own, shared by the runs with the
same leader (``loop._Split``): the same numbers as the joint RK4 step, to the last bit (a
diverging leader: ``test_compile``)."""

import dataclasses

import numpy as np
import pytest

import elsync
from elsync.scenario import load_scenario
from elsync.sim import loop as loop_module
from elsync.sim.cf import per_dof
from elsync.sim.run import prepare

NOISY = {"noise.enabled": True, "noise.wild_probability": 0.01, "disturbances.force.enabled": True,
         "disturbances.current.enabled": True,
         "follower.separation": 1.5, "t_end": 5.0}  # fmt: skip


def joint_twin(loop: loop_module.CompiledLoop) -> loop_module.CompiledLoop:
    """The same loop compiled as one joint RK4 step (no leader pass)."""
    twin = loop_module.CompiledLoop.__new__(loop_module.CompiledLoop)
    twin.__dict__.update(loop.__dict__)
    twin.native = loop_module._native(dataclasses.replace(loop.spec, lead=()), loop.dt, loop.tag)
    assert twin.native.split is None and twin.native.driver is not None
    return twin


@pytest.mark.parametrize(("scenario", "overrides", "scheme"), [
    ("paper/nominal", NOISY, "kinematic"),
    ("paper/nominal", NOISY, "dynamic"),
    ("robot/planar-noise", {"t_end": 2.0, "steady_window": [1.0, 2.0]}, "dynamic"),
])  # fmt: skip
def test_split_loop_equals_the_joint_step_bit_for_bit(scenario, overrides, scheme):
    """Noise, wild points, force and current (per-step inputs and the rest's own terms), a
    separation (a leader-side signal with a follower parameter), an arm (its leader read through
    its pose): every signal at every step equal to the joint step's."""
    sc = load_scenario(scenario, overrides)
    loop, X0, p, w = prepare(sc, scheme, 3)
    assert loop.native.split is not None
    plan = loop.native.split.plan
    assert plan.needed_u and not plan.needed_x  # the rest reads the leader's output only
    y_split, y_joint = loop.simulate(X0, p, w), joint_twin(loop).simulate(X0, p, w)
    assert np.isfinite(y_joint).all()
    np.testing.assert_array_equal(y_split, y_joint)


def test_the_leader_pass_reads_only_the_leaders_parameters():
    sc = load_scenario("paper/nominal", {"follower.separation": 1.5})
    loop, *_ = prepare(sc, "dynamic", 0)
    read = set(loop.spec.params.names_of(loop.native.split.plan.p_index))
    assert {"leader.controller.Kp", "reference.U", "follower.separation"} <= read
    # the separation enters the leader-side coordination target; nothing of the follower else
    assert all(n.startswith(("leader.", "reference.")) or n == "follower.separation" for n in read), read


def test_runs_with_the_same_leader_share_its_pass():
    loop_module.clear_lead_runs()
    base = {"t_end": 5.0, "noise.enabled": True}
    a = elsync.run("paper/nominal", scheme="kinematic", seed=1, **base)
    b = elsync.run("paper/nominal", scheme="kinematic", seed=2, **base, **{"schemes.kinematic.gains.Kp": 30.0})
    assert len(loop_module._lead_runs) == 1  # another seed and follower gain: the same leader
    np.testing.assert_array_equal(per_dof(a, "leader_position").values, per_dof(b, "leader_position").values)
    assert not np.array_equal(per_dof(a, "tau").values, per_dof(b, "tau").values)
    c = elsync.run("paper/nominal", scheme="kinematic", seed=1, **base, **{"leader.controller.Kp": 2.0})
    assert len(loop_module._lead_runs) == 2
    assert not np.array_equal(per_dof(a, "leader_position").values, per_dof(c, "leader_position").values)
    d = elsync.run("paper/nominal", scheme="kinematic", seed=1, **base, **{"leader.x0": [0.0, 0.5, 0.0]})
    assert len(loop_module._lead_runs) == 3  # another initial state: another leader
    assert not np.array_equal(per_dof(a, "leader_position").values, per_dof(d, "leader_position").values)
    again = elsync.run("paper/nominal", scheme="kinematic", seed=1, **base)
    np.testing.assert_array_equal(per_dof(a, "tau").values, per_dof(again, "tau").values)
    with pytest.raises(ValueError):  # nobody can write into a shared pass
        next(iter(loop_module._lead_runs.values()))[0] = 0.0


def test_leader_passes_beyond_the_memory_budget_are_not_kept(monkeypatch):
    monkeypatch.setattr(loop_module, "LEAD_BYTES", 1000)  # less than one pass
    loop_module.clear_lead_runs()
    ds = elsync.run("paper/nominal", scheme="kinematic", t_end=5.0)
    assert not loop_module._lead_runs and np.isfinite(per_dof(ds, "tau").values).all()


def test_schemes_of_one_leader_share_its_pass():
    """The kinematic, dynamic and baseline loops of one scenario step the same leader: one pass
    serves them all, and each gives the numbers it gives alone."""
    base = {"t_end": 5.0, "noise.enabled": True}
    alone = {}
    for scheme in ("kinematic", "dynamic", "highgain"):
        loop_module.clear_lead_runs()
        alone[scheme] = elsync.run("paper/nominal", scheme=scheme, seed=4, **base)
    loop_module.clear_lead_runs()
    for scheme in ("kinematic", "dynamic", "highgain"):
        shared = elsync.run("paper/nominal", scheme=scheme, seed=4, **base)
        for name in ("tau", "leader_position", "coordination_target", "leader_position_estimate"):
            np.testing.assert_array_equal(per_dof(shared, name).values, per_dof(alone[scheme], name).values)
    assert len(loop_module._lead_runs) == 1


def test_loops_of_one_leader_share_its_library():
    """The leader's pass is compiled on the parameters it reads alone: every scheme's loop of one
    leader (another slot layout behind it: the dynamic and the high-gain followers') loads the
    same code, compiled once (build_library's cache is by the source); another leader another."""
    import filecmp

    def lead_library(scenario, scheme, **overrides):
        loop, *_ = prepare(load_scenario(scenario, {"t_end": 5.0, **overrides}), scheme, 0)
        return loop.libraries()[0]

    first = lead_library("paper/nominal", "kinematic")
    for scheme in ("dynamic", "highgain"):
        other = lead_library("paper/nominal", scheme)
        assert other != first and filecmp.cmp(first, other, shallow=False), scheme
    assert not filecmp.cmp(first, lead_library("paper/nominal", "kinematic", **{"leader.reference.kind": "hold"}),
                           shallow=False)  # fmt: skip
