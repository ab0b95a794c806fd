"""The deployable follower: its step against the simulation, dropouts, bad input, and the
generated C against the Python step."""

import ast
import shutil
import subprocess
import sys

import numpy as np
import pytest

import elsync
from elsync.deploy import Follower, MeasurementDropout, codegen
from elsync.errors import InputError
from elsync.sim.cf import per_dof


@pytest.fixture(scope="module", params=["kinematic", "dynamic"])
def recorded(request):
    scheme = request.param
    ds = elsync.run("paper/nominal", scheme=scheme, t_end=30.0, **{"follower.sampled": True})
    rows = list(zip(ds.time.values, per_dof(ds, "leader_position_measured").values,
                    per_dof(ds, "follower_position_measured").values,
                    per_dof(ds, "follower_velocity").values, strict=True))  # fmt: skip
    return scheme, ds, rows


def test_step_reproduces_the_simulated_tau(recorded):
    scheme, ds, rows = recorded
    f = Follower("paper/nominal", scheme, t_end=30.0)
    taus = np.array([f.step(float(t), ym, yf, xd) for t, ym, yf, xd in rows])
    np.testing.assert_allclose(taus, per_dof(ds, "tau").values, rtol=0, atol=1e-12)


def test_sampled_loop_stays_close_to_the_continuous_one(recorded):
    scheme, ds, _ = recorded
    cont = elsync.run("paper/nominal", scheme=scheme, t_end=30.0)
    assert float(np.abs(per_dof(cont, "follower_position") - per_dof(ds, "follower_position")).max()) < 0.02


def test_state_restore_continues_exactly(recorded):
    scheme, _, rows = recorded
    f = Follower("paper/nominal", scheme)
    for t, ym, yf, xd in rows[:100]:
        f.step(float(t), ym, yf, xd)
    saved = f.state()
    ahead = [f.step(float(t), ym, yf, xd) for t, ym, yf, xd in rows[100:150]]
    f.restore(saved)
    again = [f.step(float(t), ym, yf, xd) for t, ym, yf, xd in rows[100:150]]
    np.testing.assert_array_equal(ahead, again)
    f.reset()
    np.testing.assert_array_equal(f.step(float(rows[0][0]), *rows[0][1:]), Follower("paper/nominal", scheme).step(
        float(rows[0][0]), *rows[0][1:]))


def test_dropouts_hold_the_last_measurement_up_to_the_limit(recorded):
    scheme, _, rows = recorded
    f = Follower("paper/nominal", scheme, max_dropouts=3)
    ref = Follower("paper/nominal", scheme)
    t0, ym0, yf0, xd0 = rows[0]
    f.step(float(t0), ym0, yf0, xd0)
    ref.step(float(t0), ym0, yf0, xd0)
    for t, _, yf, xd in rows[1:4]:
        tau = f.step(float(t), [np.nan, np.nan, np.nan], yf, xd)
        assert f.dropout and np.all(np.isfinite(tau))
        np.testing.assert_array_equal(tau, ref.step(float(t), ym0, yf, xd))  # held
    with pytest.raises(MeasurementDropout, match="missing for 4 consecutive samples"):
        f.step(float(rows[4][0]), None, rows[4][2], rows[4][3])


def test_bad_input_refused_in_one_sentence():
    f = Follower("paper/nominal", "kinematic")
    with pytest.raises(InputError, match="y_leader must be a vector of length 3"):
        f.step(0.0, [1.0, 2.0], [0, 0, 0], [0, 0, 0])
    with pytest.raises(InputError, match="follower state at t = 0.0 is not finite"):
        f.step(0.0, [0, 0, 0], [0, np.inf, 0], [0, 0, 0])
    f.step(0.0, [0, 0, 0], [0, 0, 0], [0, 0, 0])
    with pytest.raises(InputError, match="expected t = 0.01 s"):
        f.step(0.05, [0, 0, 0], [0, 0, 0], [0, 0, 0])
    with pytest.raises(MeasurementDropout, match="none before it"):
        Follower("paper/nominal", "dynamic").step(0.0, None, [0, 0, 0], [0, 0, 0])


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_generated_c_matches_the_python_step(recorded, tmp_path):
    scheme, _, rows = recorded
    f = Follower("paper/nominal", scheme)
    codegen(f, tmp_path)
    subprocess.run(["make", "-C", str(tmp_path), "CFLAGS=-O2 -Wall -Werror"], check=True, capture_output=True)
    lines = "\n".join(" ".join(f"{v:.17g}" for v in (t, *ym, *yf, *xd)) for t, ym, yf, xd in rows[:1500])
    res = subprocess.run([str(tmp_path / "follower")], input=lines, capture_output=True, text=True, check=True)
    c_tau = np.array([[float(v) for v in line.split()[1:]] for line in res.stdout.splitlines()])
    py_tau = np.array([f.step(float(t), ym, yf, xd) for t, ym, yf, xd in rows[:1500]])
    assert c_tau.shape == py_tau.shape
    np.testing.assert_allclose(c_tau, py_tau, rtol=0, atol=1e-12)


def test_a_scenario_name_that_would_end_a_c_comment_builds(tmp_path):
    """The scenario's name goes into the header's first comment: a "*/" in it ended the comment
    and the header did not compile."""
    f = Follower(elsync.load_scenario("paper/nominal", {"name": "a */ place"}), "kinematic")
    codegen(f, tmp_path)
    subprocess.run(["make", "-C", str(tmp_path), "CFLAGS=-O1 -Wall -Werror"], check=True, capture_output=True)
    assert "a * / place" in (tmp_path / "elsync_follower_api.h").read_text()


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_generated_c_holds_a_missing_leader_and_says_what_is_wrong(recorded, tmp_path):
    """The example main.c holds a NaN leader measurement as Follower does (one NaN reached the
    observer's state and every later τ was NaN), and a malformed line or a non-finite follower
    state is said on stderr, exit 2 (it stopped silently, exit 0)."""
    scheme, _, rows = recorded
    codegen(Follower("paper/nominal", scheme), tmp_path)
    subprocess.run(["make", "-C", str(tmp_path), "CFLAGS=-O1 -Wall -Werror"], check=True, capture_output=True)

    def line(t, ym, yf, xd):
        return " ".join(f"{v:.17g}" for v in (t, *ym, *yf, *xd))

    held = [(t, [np.nan] * 3 if 5 <= k < 8 else ym, yf, xd) for k, (t, ym, yf, xd) in enumerate(rows[:20])]
    res = subprocess.run([str(tmp_path / "follower")], input="\n".join(line(*r) for r in held), capture_output=True,
                         text=True, check=True)  # fmt: skip
    c_tau = np.array([[float(v) for v in ln.split()[1:]] for ln in res.stdout.splitlines()])
    f = Follower("paper/nominal", scheme)
    np.testing.assert_allclose(c_tau, [f.step(float(t), ym, yf, xd) for t, ym, yf, xd in held], rtol=0, atol=1e-12)
    good = [line(*r) for r in rows[:3]]
    for bad, said in (("1 2 3", "line 3: expected 10 numbers (t, y_leader[3], y_follower[3], xdot[3]), got 3"),
                      (good[-1] + " x", "got 10 and text"),
                      (line(rows[2][0], rows[2][1], [np.nan] * 3, rows[2][3]), "measurements are not finite"),
                      (line(rows[1][0], *rows[2][1:]), f"line 3: t = {rows[1][0]:.17g}, expected t = "),  # (repeated)
                      (line(np.nan, *rows[2][1:]), "line 3: t = nan, expected t = ")):
        res = subprocess.run([str(tmp_path / "follower")], input="\n".join([*good[:2], bad]), capture_output=True,
                             text=True)  # fmt: skip
        assert res.returncode == 2 and said in res.stderr and len(res.stdout.splitlines()) == 2, res.stderr
    # a NUL byte in the last line, no newline after it: what followed it was dropped without a word
    res = subprocess.run([str(tmp_path / "follower")], input=("\n".join(good) + "\0junk").encode(), capture_output=True)
    assert res.returncode == 2 and b"line 3: not text (a NUL byte in it)" in res.stderr, res.stderr


@pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")
def test_generated_c_holds_as_many_dropouts_as_its_follower(recorded, tmp_path):
    scheme, _, rows = recorded
    codegen(Follower("paper/nominal", scheme, max_dropouts=2**40), tmp_path / "many")  # (an int's %d: no build)
    subprocess.run(["make", "-C", str(tmp_path / "many"), "CFLAGS=-O1 -Wall -Werror"], check=True, capture_output=True)
    codegen(Follower("paper/nominal", scheme, max_dropouts=2), tmp_path)
    subprocess.run(["make", "-C", str(tmp_path), "CFLAGS=-O1 -Wall -Werror"], check=True, capture_output=True)
    lines = [" ".join(f"{v:.17g}" for v in (t, *([np.nan] * 3 if k else ym), *yf, *xd))
             for k, (t, ym, yf, xd) in enumerate(rows[:5])]  # fmt: skip
    res = subprocess.run([str(tmp_path / "follower")], input="\n".join(lines), capture_output=True, text=True)
    assert res.returncode == 2 and len(res.stdout.splitlines()) == 3  # (the first, then two held)
    assert "line 4: the leader measurement is missing for more than 2 samples" in res.stderr


def test_a_follower_pickles_and_continues_exactly(recorded):
    """A Follower (and its Scenario) go to another process: pickle found no class for the
    scenario's generated gains table; unpickled, it continues from the same state."""
    import pickle

    scheme, _, rows = recorded
    f = Follower("paper/nominal", scheme, **{f"schemes.{scheme}.gains.Kp": 2.0})
    for t, ym, yf, xd in rows[:50]:
        f.step(float(t), ym, yf, xd)
    g = pickle.loads(pickle.dumps(f))
    for sc in (g.scenario, pickle.loads(pickle.dumps(f.scenario))):
        assert sc.name == f.scenario.name and float(sc.gains(scheme)["Kp"][0, 0]) == 2.0
    saved = pickle.dumps(f)
    np.testing.assert_array_equal([g.step(float(t), ym, yf, xd) for t, ym, yf, xd in rows[50:60]],
                                  [f.step(float(t), ym, yf, xd) for t, ym, yf, xd in rows[50:60]])  # fmt: skip
    # and in a fresh interpreter, where the scenario's gains-table classes do not exist yet
    samples = [(float(t), ym.tolist(), yf.tolist(), xd.tolist()) for t, ym, yf, xd in rows[50:53]]
    code = ("import pickle, sys\nf = pickle.loads(sys.stdin.buffer.read())\n"
            f"print(repr([f.step(*s).tolist() for s in {samples!r}]))")  # fmt: skip
    fresh = subprocess.run([sys.executable, "-c", code], input=saved, capture_output=True, check=True)
    again = pickle.loads(saved)
    assert ast.literal_eval(fresh.stdout.decode()) == [again.step(*sample).tolist() for sample in samples]


def test_restore_refuses_a_ragged_state_in_a_sentence():
    f = Follower("paper/nominal", "kinematic")
    f.step(0.0, [0, 0, 0], [0, 0, 0], [0, 0, 0])
    state = f.state()
    with pytest.raises(InputError, match=r"state\['observer'\] must be \d+ numbers or None"):
        f.restore({**state, "observer": [[1.0, 2.0], [3.0]]})
    with pytest.raises(InputError, match="a state of another controller"):  # (numpy: "truth value ... ambiguous")
        f.restore({**state, "controller": np.array([1, 2])})
    with pytest.raises(InputError, match="must both be set or both None"):  # (one state() never gives)
        f.restore({**state, "last_y": None})
    with pytest.raises(InputError, match="must be 0 and None before a first step"):
        f.restore({**state, "observer": None, "last_y": None, "dropouts": 1})


def test_an_arm_at_a_singular_joint_state_is_refused():
    """A Puma at q = 0 (its wrist and elbow singular) gave 5e31 N m without a word; with the
    damped least squares of singular_threshold it is not refused."""
    f = Follower("robot/puma-nominal", "dynamic")
    with pytest.raises(InputError, match=r"singularity of its Jacobian \(condition number \d\.\d+e\+1[2-9]\)"):
        f.step(0.0, [0.5, 0.0, 0.5, 0.0, 0.0, 0.0], np.zeros(6), np.zeros(6))
    q = np.array([0.0, -0.5, 0.5, 0.0, 0.3, 0.0])  # away from it: answered
    assert np.all(np.isfinite(f.step(0.0, [0.5, 0.0, 0.5, 0.0, 0.0, 0.0], q, np.zeros(6))))
    damped = Follower("robot/puma-nominal", "dynamic", **{"control_model.singular_threshold": 1e-3})
    assert np.all(np.isfinite(damped.step(0.0, [0.5, 0.0, 0.5, 0.0, 0.0, 0.0], np.zeros(6), np.zeros(6))))


SEVEN = '''import casadi as ca
from elsync.plants import ELPlant, SignalInfo


def make():
    names = tuple(f"q{i}" for i in range(7))
    return ELPlant.from_lagrangian("seven", 7, inertia=lambda q: ca.diag(ca.DM([1.0, 2, 3, 1, 2, 3, 1])),
                                   potential=lambda q: 0 * q[0], dissipation=lambda q, qd: 0.5 * ca.sumsqr(qd),
                                   signals=SignalInfo(names, ("rad",) * 7, ("rad/s",) * 7, ("N m",) * 7))
'''


def test_a_seven_dof_plant_s_leader_position_is_no_quaternion(tmp_path, monkeypatch):
    """A plant of seven DOFs measures seven angles, not a position and a unit quaternion (an
    arm's pose of 7): its leader position with zeros after the third is a position, and the
    follower's first command is the law's, ((D + Kd) Λ + Kp) (y − x) with the virtual system on
    the leader (D = I here). The length alone made it a quaternion of norm 0, refused."""
    (tmp_path / "seven.py").write_text(SEVEN)
    monkeypatch.syspath_prepend(str(tmp_path))
    zeros = "[" + ", ".join(["0.0"] * 7) + "]"
    gains = "L1 = 2.0\nL2 = 5.0\nlam = 1.0\nKp = 10.0\nKd = 5.0\n"
    (tmp_path / "s.toml").write_text(
        f't_end = 2.0\ndt = 0.01\nsteady_window = [1.0, 2.0]\n[leader]\nplant = "seven:make"\nx0 = {zeros}\n'
        f'[leader.reference]\nkind = "hold"\nposition = {zeros}\n[leader.controller]\nKp = 10.0\nKd = 5.0\n'
        f'[follower]\nplant = "seven:make"\nx0 = {zeros}\nv0 = {zeros}\n'
        f"[schemes.kinematic.gains]\n{gains}[schemes.dynamic.gains]\n{gains}")  # fmt: skip
    y = np.array([0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 0.0])
    tau = Follower(str(tmp_path / "s.toml"), "kinematic").step(0.0, y, np.zeros(7), np.zeros(7))
    np.testing.assert_allclose(tau, ((1.0 + 5.0) * 1.0 + 10.0) * y, rtol=1e-12, atol=1e-15)
