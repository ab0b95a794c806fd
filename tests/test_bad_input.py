"""Every bad input of issue 16, and the ones found since: one sentence naming the field, file,
option or packet and what was expected; exit code 2 (1 for a failed check, 130 for an
interrupt); never a traceback (``--debug`` shows it)."""

from __future__ import annotations

import functools
import json
import re
import socket
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import elsync
from elsync.cli import app
from elsync.errors import InputError

runner = CliRunner()
SHORT = ["--set", "t_end=2", "--set", "steady_window=[1, 2]"]


def _files(tmp: Path) -> dict[str, Path]:
    """The bad files the table refers to, as {name: path}."""
    (tmp / "a_file").write_text("not a folder")
    (tmp / "latin1.toml").write_bytes('name = "café"\n'.encode("latin-1"))
    (tmp / "extends5.toml").write_text("extends = 5\n")
    (tmp / "gains5.toml").write_text("schemes = 5\n")
    (tmp / "gains_empty.toml").write_text("# no table\n")
    (tmp / "gains_extra.toml").write_text("[schemes.kinematic.gains]\nKp = 1.0\n[other]\nx = 1\n")
    (tmp / "gains_no_gains.toml").write_text("[schemes.kinematic.gains]\nKp = 1.0\n[schemes.dynamic]\nKp = 2.0\n")
    (tmp / "gains_beside.toml").write_text("[schemes.kinematic]\nlam = 2.0\n[schemes.kinematic.gains]\nKp = 1.0\n")
    (tmp / "cycle.toml").write_text('extends = "cycle.toml"\n')
    (tmp / "badoverrides").mkdir()
    (tmp / "badoverrides" / "metrics.json").write_text(json.dumps({"run_id": "x", "scenario_source": "paper/nominal",
                                                                  "scheme": "kinematic", "seed": 0, "overrides": [1]}))
    (tmp / "gains_latin1.toml").write_bytes("[schemes.kinematic.gains]\nKp = 1 # é\n".encode("latin-1"))
    (tmp / "bad.json").mkdir()
    (tmp / "bad.json" / "metrics.json").write_text('{"run_id": ')
    (tmp / "runfolder").mkdir()
    (tmp / "runfolder" / "metrics.json").write_text(json.dumps({"scenario": "paper/nominal", "scheme": "kinematic"}))
    base = tmp / "sub"
    base.mkdir()
    (base / "base.toml").write_text('extends = "paper/nominal"\nt_end = 2.0\nsteady_window = [1.0, 2.0]\n')
    (base / "child.toml").write_text('extends = "base.toml"\n')  # relative to its own folder
    return {p.name: p for p in tmp.iterdir()}


def _busy_port() -> tuple[socket.socket, int]:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s, s.getsockname()[1]


# (id, arguments with {file} placeholders (the file's name, "_" for "."), exit code, what the message must say)
CLI = [
    ("gains-table-without-gains", ["run", "paper/nominal", "--gains", "{gains_no_gains_toml}", "--out", "{tmp}/r"], 2,
     "schemes.dynamic must hold a table [schemes.dynamic.gains]"),  # (it was ignored without a word)
    ("gains-beside-their-table", ["run", "paper/nominal", "--gains", "{gains_beside_toml}", "--out", "{tmp}/r"], 2,
     "[schemes.kinematic] holds ['lam'] beside its gains"),
    ("arm-hold-without-position", ["run", "robot/planar-nominal", "--set", "leader.reference.kind=hold", "--out",
                                   "{tmp}/r"], 2, "'leader.reference.position': required for an arm's 'hold'"),
    ("udp-loop-seconds-not-whole", ["udp-loop", "paper/nominal", "--seconds", "0.5", "--rate", "3"], 2,
     "--seconds 0.5 is not a whole number of samples at --rate 3 Hz"),
    ("udp-loop-of-an-arm", ["udp-loop", "robot/planar-nominal", "--seconds", "1"], 2,  # (the child's reason lost)
     "scenario robot/planar-nominal is an arm's; the UDP loop's packets carry a ship's"),
    ("udp-loop-of-two-followers", ["udp-loop", "paper/unrep-two-sided", "--seconds", "1"], 2,
     "scenario paper/unrep-two-sided has 2 followers; the UDP loop runs one"),
    ("scheduler-not-an-address", ["sweep", "paper/nominal", "--out", "{tmp}/s", "--scheduler", "garbage"], 2,
     "--scheduler garbage: not a scheduler's address"),
    ("memory-guard-short-numbers", ["run", "paper/nominal", "--set", "t_end=1e300", "--out", "{tmp}/r"], 2,
     "1e+302 steps of dt = 0.01 s"),
    ("out-is-a-file", ["run", "paper/nominal", "--out", "{a_file}", *SHORT], 2, "--out: {a_file} is a file"),
    ("out-unwritable", ["run", "paper/nominal", "--out", "/proc/elsync-out", *SHORT], 2, "--out: cannot write in"),
    ("leader-out-unwritable", ["leader", "--out", "/proc/elsync-out"], 2, "--out: cannot write in"),
    ("codegen-out-file", ["codegen", "paper/nominal", "--out", "{a_file}"], 2, "is a file, not a folder"),
    ("sweep-out-file", ["sweep", "paper/nominal", "--out", "{a_file}"], 2, "is a file, not a folder"),
    ("paper-out-file", ["paper", "--out", "{a_file}"], 2, "is a file, not a folder"),
    ("tune-out-folder", ["tune", "paper/nominal", "--out", "{sub}"], 2, "is a folder; name the gains file"),
    ("scenario-not-utf8", ["run", "{latin1_toml}", "--out", "{tmp}/r"], 2, "is not UTF-8 text"),
    ("extends-5", ["run", "{extends5_toml}", "--out", "{tmp}/r"], 2, "'extends' must name a scenario"),
    ("gains-schemes-5", ["run", "paper/nominal", "--gains", "{gains5_toml}", "--out", "{tmp}/r"], 2,
     "'schemes' must be tables"),
    ("gains-no-table", ["run", "paper/nominal", "--gains", "{gains_empty_toml}", "--out", "{tmp}/r"], 2,
     "has no [schemes.<scheme>.gains] table"),
    ("gains-not-utf8", ["run", "paper/nominal", "--gains", "{gains_latin1_toml}", "--out", "{tmp}/r"], 2,
     "is not UTF-8 text"),
    ("replay-bad-json", ["replay", "{bad_json}"], 2, "is not a run record"),
    ("replay-run-folder", ["replay", "{runfolder}"], 2, "is not a sweep's run record (no run_id, scenario_source"),
    ("replay-no-record", ["replay", "{sub}"], 2, "RUN_DIR must be a sweep's runs/<run-id> folder"),
    ("codegen-scheme-foo", ["codegen", "paper/nominal", "--scheme", "foo", "--out", "{tmp}/c"], 2,
     "scheme must be one of kinematic, dynamic"),
    ("run-scheme-foo", ["run", "paper/nominal", "--scheme", "foo", "--out", "{tmp}/r", *SHORT], 2,
     "scheme must be one of"),
    ("t_end-1e9", ["run", "paper/nominal", "--set", "t_end=1e9", "--out", "{tmp}/r"], 2, "GiB"),
    ("dt-1e-9", ["run", "paper/nominal", "--set", "dt=1e-9", "--out", "{tmp}/r"], 2, "would need"),
    ("t_end-true", ["run", "paper/nominal", "--set", "t_end=true", "--out", "{tmp}/r"], 2,
     "'t_end': must be a number, got true"),
    ("enabled-yes", ["run", "paper/nominal", "--set", "saturation.enabled=yes", "--out", "{tmp}/r"], 2,
     "'saturation.enabled': Input should be a valid boolean"),
    ("gain-nan", ["run", "paper/nominal", "--set", "schemes.kinematic.gains.Kp=nan", "--out", "{tmp}/r"], 2,
     "'schemes.kinematic.gains.Kp': must be a finite number"),
    ("set-no-key", ["run", "paper/nominal", "--set", "=5", "--out", "{tmp}/r"], 2, "--set expects KEY=VALUE"),
    ("set-twice", ["run", "paper/nominal", "--set", "t_end=5", "--set", "t_end=6", "--out", "{tmp}/r"], 2,
     "--set t_end given twice"),
    ("set-bad-toml", ["run", "paper/nominal", "--set", "schemes.kinematic.gains.Kp=[1,2", "--out", "{tmp}/r"], 2,
     "is not valid TOML"),
    ("grid-key-twice", ["sweep", "paper/nominal", "--out", "{tmp}/s", "--grid", "t_end=5,10", "--grid", "t_end=20"],
     2, "--grid t_end given twice"),
    ("grid-bad", ["sweep", "paper/nominal", "--out", "{tmp}/s", "--grid", "t_end"], 2, "--grid expects KEY=V1,V2"),
    ("field-unknown", ["run", "paper/nominal", "--set", "noise.sdt=1", "--out", "{tmp}/r"], 2,
     "'noise.sdt' is not a known field"),
    ("port-70000", ["serve-follower", "paper/nominal", "--port", "70000"], 2, "--port must be a port number"),
    ("port-minus-1", ["serve-follower", "paper/nominal", "--port", "-1"], 2, "--port must be a port number"),
    ("rate-0", ["serve-follower", "paper/nominal", "--port", "9999", "--rate", "0"], 2,
     "--rate must be a positive number"),
    ("idle-timeout-minus-1", ["serve-follower", "paper/nominal", "--port", "9999", "--idle-timeout", "-1"], 2,
     "--idle-timeout must be a positive number"),
    ("port-in-use", ["serve-follower", "paper/nominal", "--port", "{busy_port}", "--idle-timeout", "0.2"], 2,
     "cannot listen on 127.0.0.1:{busy_port}"),
    ("unknown-host", ["serve-plant", "paper/nominal", "--follower", "no-such-host.invalid:9000", "--seconds", "1"], 2,
     "unknown host 'no-such-host.invalid'"),
    ("plant-rate-0", ["serve-plant", "paper/nominal", "--follower", "127.0.0.1:9000", "--rate", "0"], 2,
     "--rate must be a positive number"),
    ("plant-seconds", ["serve-plant", "paper/nominal", "--follower", "127.0.0.1:9000", "--seconds", "0.0015"], 2,
     "--seconds 0.0015 is not a whole number of samples"),
    ("udp-loop-rate-0", ["udp-loop", "paper/nominal", "--rate", "0"], 2, "--rate must be a positive number"),
    ("udp-loop-seconds-1e308", ["udp-loop", "paper/nominal", "--seconds", "1e308"], 2,  # (OverflowError of round())
     "--seconds 1e+308 at --rate 100 Hz is inf samples: --seconds × --rate must be 1 to 1e+08"),
    ("udp-loop-rate-1e-300", ["udp-loop", "paper/nominal", "--seconds", "1", "--rate", "1e-300"], 2,
     "--seconds 1 at --rate 1e-300 Hz is 1e-300 samples"),  # (it passed as a whole number of none)
    ("t_end-10-to-400", ["run", "paper/nominal", "--set", f"t_end={10**400}", "--out", "{tmp}/r"], 2,
     "scenario field 't_end': Input should be a valid number"),  # (OverflowError: int too large to convert)
    ("check-two-followers", ["check", "paper/unrep-two-sided"], 2, "has 2 followers"),
    ("paper-scheme-foo", ["paper", "--out", "{tmp}/p", "--schemes", "kinematic,foo"], 2, "scheme must be one of"),
    ("follower-override-no-effect", ["run", "paper/unrep-two-sided", "--set", "follower.x0=[0,0,0]",
                                     "--out", "{tmp}/r"], 2, "every follower of [[followers]] sets x0"),
    ("followers-index", ["run", "paper/unrep-two-sided", "--set", "followers.7.x0=[0,0,0]", "--out", "{tmp}/r"], 2,
     "'followers.7.x0': '7' is not an entry of the 2 there"),
    ("scenario-missing", ["run", "nope/nothing", "--out", "{tmp}/r"], 2, "is neither a packaged name nor a file"),
    ("window-without-samples", ["run", "paper/nominal", "--set", "t_end=2", "--set", "steady_window=[1.001,1.002]",
                                "--out", "{tmp}/r"], 2, "'steady_window': [1.001, 1.002] holds no sample"),
    ("sweep-two-followers", ["sweep", "paper/unrep-two-sided", "--out", "{tmp}/s"], 2, "has 2 followers"),
    ("tune-weights-nan", ["tune", "paper/nominal", "--weights", "region=nan,estimation=0.5,effort=0.5",
                          "--out", "{tmp}/g.toml"], 2, "--weights expects"),
    ("tune-weights-twice", ["tune", "paper/nominal", "--weights", "region=1,region=5", "--out", "{tmp}/g.toml"], 2,
     "each once"),
    ("tune-weights-zero", ["tune", "paper/nominal", "--weights", "region=0,estimation=0,effort=0", "--out",
                           "{tmp}/g.toml"], 2, "at least one weight must be above 0"),  # (J = 0: the start came back)
    ("tune-protocol-region-weight", ["tune", "paper/nominal", "--scheme", "dynamic", "--objective", "protocol",
                                     "--weights", "region=5", "--out", "{tmp}/g.toml"], 2,
     "--weights region: --objective protocol weighs the effort only"),  # (it was ignored)
    ("protocol-parameter-not-a-gain", ["protocol", "--parameter", "t_end"], 2,
     "--parameter must be one of the dynamic scheme's gains, schemes.dynamic.gains.NAME with NAME one of L1, L2, "
     "lam, Kp, Kd"),
    ("animate-fps-inf", ["animate", "{runfolder}", "--fps", "inf"], 2, "--fps"),
    ("check-samples-huge", ["check", "paper/nominal", "--samples", "100000000"], 2, "--samples"),
    ("check-samples-1", ["check", "paper/nominal", "--samples", "1"], 2, "--samples"),  # (said without its name)
    ("paper-schemes-empty", ["paper", "--out", "{tmp}/p", "--schemes", ""], 2, "--schemes expects"),
    ("gains-extra-table", ["run", "paper/nominal", "--gains", "{gains_extra_toml}", "--out", "{tmp}/r"], 2,
     "only [schemes.<scheme>.gains] tables belong here"),
    ("protocol-bracket", ["protocol", "--bracket", "-10,-1"], 2, "--bracket must be LOW,HIGH with 0 < LOW < HIGH"),
    ("replay-overrides-list", ["replay", "{badoverrides}"], 2, "overrides as a table"),
    ("scheme-table-false", ["run", "paper/nominal", "--set", "schemes.highgain=false", "--out", "{tmp}/r"], 2,
     "'schemes.highgain': must be a table [schemes.highgain.gains], got False"),
    ("first-entry-named", ["run", "paper/unrep-two-sided", "--set", "followers.0.v0=[nan,0,0]", "--out", "{tmp}/r"],
     2, "'followers.0.v0"),
    ("followers-empty", ["run", "paper/unrep-two-sided", "--set", "followers=[]", "--out", "{tmp}/r"], 2,
     "'followers'"),
    ("noise-frequency-negative", ["run", "paper/nominal", "--set", "noise.frequency=-1", "--out", "{tmp}/r"], 2,
     "'noise.frequency': Input should be greater than or equal to 0"),
    ("quoted-number", ["run", "paper/nominal", "--set", 't_end="2"', "--out", "{tmp}/r"], 2,
     "'t_end': must be a number, got the string '2'"),
    ("extends-cycle", ["run", "{cycle_toml}", "--out", "{tmp}/r"], 2, "'extends' chain too deep (a cycle"),
]  # fmt: skip


@pytest.fixture
def files(tmp_path):
    return _files(tmp_path) | {"tmp": tmp_path}


def _norm(text: str) -> str:
    return " ".join(text.split())


@pytest.mark.parametrize(("case", "args", "code", "says"), CLI, ids=[c[0] for c in CLI])
def test_the_command_line_refuses_in_one_sentence(files, case, args, code, says):
    busy, port = _busy_port()
    try:
        values = {**{k: str(v) for k, v in files.items()}, "busy_port": str(port)}
        keyed = {k.replace(".", "_"): v for k, v in values.items()}
        args = [a.format(**keyed) for a in args]
        res = runner.invoke(app, args)
    finally:
        busy.close()
    assert res.exception is None or isinstance(res.exception, SystemExit), f"{case}: {res.exception!r}"
    assert "Traceback" not in res.output
    assert res.exit_code == code, res.output
    assert _norm(says.format(**keyed)) in _norm(res.output), res.output


def test_debug_shows_the_traceback(tmp_path):
    from elsync import cli

    try:
        res = runner.invoke(app, ["--debug", "run", "paper/nominal", "--set", "t_end=true", "--out", str(tmp_path)])
    finally:
        cli._DEBUG["on"] = False
    assert isinstance(res.exception, InputError)


def test_an_interrupt_is_one_line_and_130(tmp_path, monkeypatch):
    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sys.modules["elsync.sim.run"], "run", interrupted)
    res = runner.invoke(app, ["run", "paper/nominal", "--out", str(tmp_path)])
    assert res.exit_code == 130 and "interrupted" in res.output and "Traceback" not in res.output


def test_an_unexpected_error_is_one_sentence(tmp_path, monkeypatch):
    def broken(*a, **k):
        raise ZeroDivisionError("something deep")

    monkeypatch.setattr(sys.modules["elsync.sim.run"], "run", broken)
    res = runner.invoke(app, ["run", "paper/nominal", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "ZeroDivisionError: something deep" in res.output and "--debug" in res.output


def test_a_relative_extends_is_read_from_the_files_own_folder(files, monkeypatch, tmp_path):
    monkeypatch.chdir("/")
    sc = elsync.load_scenario(files["sub"] / "child.toml")
    assert sc.t_end == 2.0


# the Python API: (id, call, what the InputError says)
def _follower():
    return elsync.Follower("paper/nominal", "kinematic")


API = [
    ("run-None", lambda: elsync.run(None), "scenario must be a packaged name, a TOML path or a Scenario, got None"),
    ("run-123", lambda: elsync.run(123), "got 123"),
    ("follower-scheme-foo", lambda: elsync.Follower("paper/nominal", "foo"), "scheme must be one of"),
    ("follower-string-y", lambda: _follower().step(0.0, "abc", [0, 0, 0], [0, 0, 0]), "y_leader must be a vector"),
    ("follower-string-x", lambda: _follower().step(0.0, [0, 0, 0], "x", [0, 0, 0]), "x must be a vector"),
    ("restore-empty", lambda: _follower().restore({}), "state must be what Follower.state() returns"),
    ("restore-short", lambda: (f := _follower()).restore({**f.state(), "observer": [1.0, 2.0]}),
     "state['observer'] must be 6 numbers, got 2"),
    ("restore-nan", lambda: (f := _follower()).restore({**f.state(), "observer": [float("nan")] * 6}),
     "state['observer'] must be finite"),
    ("restore-strings", lambda: (f := _follower()).restore({**f.state(), "last_y": ["1", "2", "3"]}),
     "state['last_y'] must be 3 numbers or None"),
    ("restore-bool", lambda: (f := _follower()).restore({**f.state(), "dropouts": True}),
     "state['dropouts'] must be an integer from 0 to max_dropouts = 10"),
    ("restore-too-many-dropouts", lambda: (f := _follower()).restore({**f.state(), "dropouts": 10**6}),
     "state['dropouts'] must be an integer from 0 to max_dropouts"),
    ("restore-other-scheme", lambda: elsync.Follower("paper/nominal", "dynamic").restore(_follower().state()),
     "a state of another controller"),
    ("step-strings", lambda: _follower().step(0.0, ["1", "2", "3"], [0, 0, 0], [0, 0, 0]), "y_leader must be a vector"),
    ("step-bools", lambda: _follower().step(0.0, [True, False, True], [0, 0, 0], [0, 0, 0]),
     "y_leader must be a vector"),
    ("seed-2**64", lambda: elsync.run("paper/nominal", seed=2**64, t_end=1.0), "seed must be an integer from 0"),
    ("scheme-list", lambda: elsync.run("paper/nominal", scheme=["kinematic"], t_end=1.0), "scheme must be one of"),
    ("overrides-list", lambda: elsync.load_scenario("paper/nominal", [("t_end", 2)]), "overrides must be a mapping"),
    ("override-int-key", lambda: elsync.load_scenario("paper/nominal", {5: 2}), "a field is named by a dotted string"),
    ("grid-list", lambda: elsync.run_batch("paper/nominal", "kinematic", seeds=1, grid=[1, 2]),
     "grid must map scenario fields"),
    ("grid-scalar", lambda: elsync.run_batch("paper/nominal", "kinematic", seeds=1, grid={"t_end": 2.0}),
     "grid['t_end'] must be a list of values"),
    ("grid-empty", lambda: elsync.run_batch("paper/nominal", "kinematic", seeds=1, grid={"t_end": []}),
     "grid['t_end'] is empty"),
    ("seeds-twice", lambda: elsync.run_batch("paper/nominal", seeds=[1, 1]), "has a seed twice"),
    ("separation-np-nan", lambda: elsync.load_scenario("paper/nominal", {"follower.separation": np.float32("nan")}),
     "'follower.separation': must be a finite number"),
    ("x0-np-nan", lambda: elsync.load_scenario("paper/nominal", {"follower.x0": np.array([np.nan, 0, 0])}),
     "must be a finite number"),
    ("decimal-nan", lambda: elsync.load_scenario("paper/nominal", {"follower.separation": __import__("decimal")
                                                                   .Decimal("NaN")}), "must be a finite number"),
    ("string-nan", lambda: elsync.load_scenario("paper/nominal", {"follower.separation": '"nan"'}),
     "got the string 'nan'"),
    ("seed-True", lambda: elsync.run("paper/nominal", seed=True, t_end=1.0),
     "seed must be an integer from 0 to 2**63 - 1, got True"),
    ("max-dropouts-True", lambda: elsync.Follower("paper/nominal", "kinematic", max_dropouts=True),
     "max_dropouts must be a non-negative integer"),
    ("batch-0-seeds", lambda: elsync.run_batch("paper/nominal", seeds=0), "seeds must be a positive count"),
    ("batch-no-seeds", lambda: elsync.run_batch("paper/nominal", seeds=[]), "the list of seeds is empty"),
    ("t-bool", lambda: _follower().step(True, [0, 0, 0], [0, 0, 0], [0, 0, 0]), "t must be a finite time"),
    ("model-file-unknown", lambda: __import__("elsync.plants.arm", fromlist=["model_file"]).model_file("my_arm.urdf"),
     "no shipped URDF named 'my_arm.urdf'; shipped: planar2.urdf, puma560.urdf"),
    # (found by a hunt for bad input: each raised from deep inside, or ran nothing without a word)
    ("plant-options-date", lambda: elsync.load_scenario("paper/nominal", {
        "follower.plant.model": "elsync.plants.vessel:cybership2",
        "follower.plant.options": {"when": __import__("datetime").date(1979, 5, 27)}}),
     "'follower.plant.options': numbers, strings, booleans, lists and tables only"),
    ("arm-singular-start", lambda: elsync.run("robot/planar-nominal", t_end=1.0, steady_window=[0.5, 1.0],
                                              **{"follower.x0": [0.3, 0.0]}),  # (q2 = 0: stretched out)
     "follower.x0: [0.3, 0.0] is a singular configuration of the arm (|det J| = 0)"),
    ("puma-singular-start", lambda: elsync.run("robot/puma-nominal", t_end=0.1, steady_window=[0.05, 0.1],
                                               **{"follower.x0": [0.0] * 6}),  # (its first step finite: 1e90 N m)
     "follower.x0: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0] is a singular configuration of the arm (|det J| = 0)"),
    ("arm-singular-leader-start", lambda: elsync.run("robot/planar-nominal", t_end=1.0, steady_window=[0.5, 1.0],
                                                     **{"leader.x0": [0.0, 0.0]}),
     "(leader.plant.singular_threshold > 0)"),
    ("check-0-samples", lambda: elsync.check(elsync.load_scenario("paper/nominal"), "kinematic", 0),
     "samples: the envelope's instants, a whole number of 2 or more (got 0)"),
    ("batch-float-seeds", lambda: elsync.run_batch("paper/nominal", seeds=1.5), "seeds must be a positive count"),
    ("batch-None-seeds", lambda: elsync.run_batch("paper/nominal", seeds=None), "seeds must be a positive count"),
    ("batch-float-in-seeds", lambda: elsync.run_batch("paper/nominal", seeds=[0, 1.5]), "(whole numbers ≥ 0)"),
    ("sweep-0-seeds", lambda: __import__("elsync.sweeps", fromlist=["sweep"]).sweep("paper/nominal", "kinematic",
                                                                                   "/tmp/never", seeds=0),
     "seeds: a positive whole number of seeds a grid point, got 0"),
    ("sweep-out-file", lambda: __import__("elsync.sweeps", fromlist=["sweep"]).sweep("paper/nominal", "kinematic",
                                                                                    "/etc/hostname"),
     "out: /etc/hostname is a file, not a folder"),
    ("follower-metrics-of-one", lambda: elsync.follower_metrics(_short_run(), "paper/nominal"),
     "the run has one follower (no follower dimension)"),
    ("save-to-a-folder", lambda: elsync.save(_short_run(), "/tmp"), "save: /tmp is a folder; give the file"),
    ("forces-limits-text", lambda: elsync.plot.forces(_short_run(), limits="abc"),
     "limits must be 3 positive numbers, one per force component (x, y, psi), or one for all; got 'abc'"),
    ("forces-negative-t_end", lambda: elsync.plot.forces(_short_run(), t_end=-1), "t_end must be a positive number"),
    ("trajectory-not-a-run", lambda: elsync.plot.trajectory({"a": _short_run(), "b": 5}),
     "'b' is a int, not a run of elsync.run"),
    ("animation-frames-text", lambda: elsync.plot.animation(_short_run(), frames="x"),
     "frames must be a whole number of instants"),
    ("batch-grid-of-another-scheme", lambda: elsync.run_batch("paper/nominal", "kinematic", grid={
        "schemes.dynamic.gains.Kp": [1.0, 2.0]}),
     "grid schemes.dynamic.gains.Kp: sets the scheme 'dynamic', but the runs are of the 'kinematic' scheme"),
    ("sweep-grid-of-another-scheme", lambda: __import__("elsync.sweeps", fromlist=["sweep"]).sweep(
        "paper/nominal", "kinematic", "/tmp/never", grid={"schemes.dynamic.gains.Kp": [1.0, 2.0]}),
     "grid schemes.dynamic.gains.Kp: sets the scheme 'dynamic', but the runs are of the 'kinematic' scheme"),
    ("errors-of-a-dict", lambda: elsync.plot.errors({"k": _short_run()}),
     "errors: draws one run (a dataset of elsync.run), got a dict"),
    ("trajectory-ship-beside-arm", lambda: elsync.plot.trajectory({"ship": _short_run(), "arm": elsync.run(
        "robot/planar-nominal", t_end=0.05, steady_window=[0.02, 0.05])}),
     "the runs drawn together must have the same DOFs; 'ship' has x, y, psi, 'arm' x, z"),
    ("per-dof-of-a-list", lambda: elsync.per_dof([1, 2], "tau"),
     "per_dof takes a run (a dataset of elsync.run) and a signal's name, got a list"),
    ("per-dof-of-a-list-of-names", lambda: elsync.per_dof(_short_run(), ["tau"]),
     "per_dof takes a run (a dataset of elsync.run) and a signal's name, got the name ['tau']"),
    ("follower-ragged-measurement", lambda: _follower().step(0.0, [0.0, [1.0, 2.0], 0.0], [-1.5, 1.0, -0.04],
                                                             [0.2, 0.0, 0.0]),
     "y_leader must be a vector of 3 numbers, got [0.0, [1.0, 2.0], 0.0]"),
    ("check-properties-no-samples", lambda: elsync.plants.check_properties(elsync.plants.cybership2(), samples=0),
     "check_properties: samples must be a whole number ≥ 1, got 0"),
    ("check-properties-nan-tol", lambda: elsync.plants.check_properties(elsync.plants.cybership2(), tol=float("nan")),
     "check_properties: tol must be a finite number ≥ 0, got nan"),
    ("scenario-built-directly", lambda: elsync.Scenario(t_end="x"),
     "scenario field 't_end': must be a number, got the string 'x'"),
    ("metrics-of-a-number-scenario", lambda: elsync.metrics(_short_run().assign_attrs(scenario=5)),
     "metrics: the dataset's scenario attribute is not a scenario's TOML, as elsync.run writes it: 5"),
    ("metrics-of-a-broken-scenario", lambda: elsync.metrics(_short_run().assign_attrs(scenario="t_end = [")),
     "metrics: the dataset's scenario attribute is not a scenario's TOML"),
    ("animation-one-frame", lambda: elsync.plot.animation(_short_run(), frames=np.int64(1)),
     "frames must be a whole number of instants, 2 or more (got "),
    # (a sweep's arguments before any cluster: 0 workers waited for none forever, a scheme it
    # does not know failed every run, a Scenario's records had no name to replay or resume by)
    ("sweep-no-workers", lambda: elsync.sweep("paper/nominal", "kinematic", "/nonexistent/o", workers=0),
     "workers: a positive whole number of local Dask workers, got 0"),
    ("sweep-workers-string", lambda: elsync.sweep("paper/nominal", "kinematic", "/nonexistent/o", workers="a"),
     "workers: a positive whole number of local Dask workers, got 'a'"),
    ("sweep-unknown-scheme", lambda: elsync.sweep("paper/nominal", "nope", "/nonexistent/o"),
     "scheme must be one of kinematic, dynamic"),
    ("sweep-a-scenario-object", lambda: elsync.sweep(elsync.load_scenario("paper/nominal"), "kinematic",
                                                     "/nonexistent/o"),
     "scenario: a packaged scenario's name or a TOML file's path, got a Scenario"),
    ("save-none", lambda: elsync.save(None, "/nonexistent/r.nc"), "save: writes a run's dataset (of elsync.run), got"),
    ("save-to-none", lambda: elsync.save(_short_run(), None), "save: path must be the file to write, got None"),
    ("save-under-a-file", lambda: elsync.save(_short_run(), f"{__file__}/r.nc"),  # (FileExistsError of mkdir)
     f"cannot be written, {__file__} is a file, not a folder"),
    ("metrics-of-none", lambda: elsync.metrics(None), "metrics: takes a run's dataset (of elsync.run"),
    ("codegen-of-a-string", lambda: elsync.codegen("x", "/nonexistent/c"), "codegen: writes a Follower's C"),
    ("codegen-into-a-file", lambda: elsync.codegen(_follower(), __file__), "is a file, not a folder"),
    # (a run of another seed or scheme was measured and labelled as asked; wrong types raised deep)
    ("metrics-of-another-seed", lambda: elsync.coordination_metrics(_short_run(), "paper/nominal", "kinematic", 5),
     "coordination_metrics: the dataset is seed 0's run, not seed 5's"),
    ("metrics-of-another-scheme", lambda: elsync.coordination_metrics(_short_run(), "paper/nominal", "dynamic", 0),
     "coordination_metrics: the dataset is a run of the kinematic scheme, not of 'dynamic'"),
    ("metrics-seed-string", lambda: elsync.coordination_metrics(_short_run(), "paper/nominal", "kinematic", "x"),
     "coordination_metrics: seed must be a whole number ≥ 0, got 'x'"),
    ("metrics-gains-string", lambda: elsync.coordination_metrics(_short_run(), "paper/nominal", "kinematic", 0, "x"),
     "coordination_metrics: gains must be a table of the scheme's gains, got 'x'"),
    ("puma-payload-string", lambda: elsync.plants.puma560(payload="a"), "payload must be a number ≥ 0 (kg, at the "),
    ("puma-payload-nan", lambda: elsync.plants.puma560(payload=float("nan")), "payload must be a number ≥ 0"),
    ("sweep-too-many-runs", lambda: elsync.sweep("paper/noise", "kinematic", "/nonexistent/o", seeds=10**11),
     "seeds × grid points: 100000000000 × 1 = 100000000000 runs, more than a sweep takes"),
    ("sweep-grid-too-large", lambda: elsync.sweep("paper/noise", "kinematic", "/nonexistent/o", grid={
        f"schemes.kinematic.gains.{k}": list(range(1, 101)) for k in ("L1", "L2", "Kp", "Kd")}),  # (not built)
     "seeds × grid points: 1 × 100000000 = 100000000 runs"),
]  # fmt: skip


def test_a_file_extending_a_scenario_without_a_name_of_its_own_is_named_by_its_path(tmp_path, monkeypatch):
    """Its runs were labelled as the scenario it changes (paper/nominal, with other gains); a
    name of its own stands, and a packaged scenario keeps its own."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "e.toml").write_text('extends = "paper/nominal"\nt_end = 2\n')
    (tmp_path / "f.toml").write_text('extends = "e.toml"\nname = "mine"\n')
    (tmp_path / "g.toml").write_text('extends = "f.toml"\n')
    assert [elsync.load_scenario(f).name for f in ("e.toml", "f.toml", "g.toml")] == ["e.toml", "mine", "g.toml"]
    assert elsync.load_scenario("paper/noise").name == "paper/noise"


def test_a_scenario_s_error_is_one_sentence_however_it_is_built():
    """elsync.Scenario(...) built directly says the field as load_scenario does, and neither is
    wrapped in the other ("scenario: scenario field ..."); pydantic's own model_validate keeps
    its report, an error a field."""
    from pydantic import ValidationError

    for build in (lambda: elsync.load_scenario("paper/nominal", {"t_end": "x"}), lambda: elsync.Scenario(t_end="x")):
        with pytest.raises(InputError) as info:
            build()
        assert str(info.value) == "scenario field 't_end': must be a number, got the string 'x'"
    res = runner.invoke(app, ["run", "paper/nominal", "--set", "t_end=x"])
    assert res.exit_code == 2 and "error: scenario field 't_end'" in res.output, res.output
    with pytest.raises(ValidationError) as info:
        elsync.Scenario.model_validate({"t_end": "x"})
    assert [e["loc"] for e in info.value.errors()] == [("t_end",), ("follower",), ("schemes",)]
    data = elsync.load_scenario("paper/nominal").data() | {"followers": [{"name": "a", "x0": [1.0, 2.0]}]}
    with pytest.raises(InputError, match=r"^scenario field 'followers.0.x0': must have 3 entries"):
        elsync.Scenario(**data)


def test_a_follower_on_unix_time_refuses_a_repeated_or_halved_step():
    """The sample-time check was relative to t: at t = 1.7e9 s (a Unix time) a repeated sample,
    a step back and a half step all passed."""
    f = _follower()
    t0, y = 1.7e9, ([0.0, 0.0, 0.0], [-1.5, 1.0, -0.04], [0.2, 0.0, 0.0])
    f.step(t0, *y)
    f.step(t0 + f.dt, *y)  # (the next sample, to t's own rounding)
    for t in (t0 + f.dt, t0, t0 + 1.5 * f.dt):
        with pytest.raises(InputError, match="step called at t = .* expected t ="):
            f.step(t, *y)


def test_the_figures_take_numpy_s_numbers(tmp_path):
    ds = _short_run()
    assert elsync.plot.forces(ds, t_end=np.float64(1.5)) is not None
    anim = elsync.plot.animation(ds, frames=np.int64(3), fps=np.float32(5.0))
    anim.save(tmp_path / "a.gif", writer="pillow")
    assert (tmp_path / "a.gif").stat().st_size > 0


@functools.cache
def _short_run():
    return elsync.run("paper/nominal", t_end=2.0, steady_window=[1.0, 2.0])


@pytest.mark.parametrize(("case", "call", "says"), API, ids=[c[0] for c in API])
def test_the_api_refuses_in_one_sentence(case, call, says):
    with pytest.raises(InputError) as info:
        call()
    assert says in str(info.value)


def test_the_follower_takes_numpy_times_and_survives_a_huge_state():
    f = _follower()
    tau = f.step(np.float32(0.0), [0.0, 0.0, 0.0], [-1.5, 1.0, -0.04], [0.2, 0.0, 0.0])
    assert np.all(np.isfinite(tau))
    saved = f.state()
    with pytest.raises(InputError, match="the controller's force is not finite"):
        f.step(0.01, [1e308] * 3, [1e308] * 3, [1e308] * 3)
    assert np.array_equal(f.state()["observer"], saved["observer"])  # the observer left as it was
    assert np.all(np.isfinite(f.step(0.01, [0.0, 0.0, 0.0], [-1.5, 1.0, -0.04], [0.2, 0.0, 0.0])))


def test_a_damaged_sweep_record_is_run_again(tmp_path):
    from elsync.sweeps import sweep

    out = tmp_path / "s"
    sweep("paper/nominal", "kinematic", out, seeds=2, grid={"t_end": [2.0]}, workers=1)
    record = next((out / "runs").glob("*/metrics.json"))
    record.write_text(record.read_text()[:20])  # truncated
    again = sweep("paper/nominal", "kinematic", out, seeds=2, grid={"t_end": [2.0]}, workers=1)
    assert again["damaged"] == [record.parent.name] and again["ran"] == 1 and again["finished"] == 2


URDF = [
    ("not-xml", lambda s: "<robot><link name=", "is not well-formed XML"),
    ("zero-axis", lambda s: re.sub(r'<axis xyz="[^"]*"/>', '<axis xyz="0 0 0"/>', s, count=1),
     "joint 'joint1' of zero-axis.urdf has no direction"),
    ("negative-mass", lambda s: re.sub(r'<mass value="[^"]*"/>', '<mass value="-1.0"/>', s, count=1),
     "link 'link1' of negative-mass.urdf has the mass -1.0"),
    ("no-such-base", lambda s: s, "base: no link 'nope' in no-such-base.urdf; links: base_link"),
    ("not-a-number", lambda s: re.sub(r'<mass value="[^"]*"/>', '<mass value="heavy"/>', s, count=1),
     "link 'link1' of not-a-number.urdf: value='heavy' is not a number"),
    ("short-origin", lambda s: re.sub(r'<origin xyz="[^"]*"', '<origin xyz="0 0"', s, count=1),
     "of short-origin.urdf: xyz='0 0' is not 3 numbers"),
    ("negative-effort", lambda s: re.sub(r'effort="[^"]*"', 'effort="-1"', s, count=1),
     "joint 'joint1' of negative-effort.urdf: its <limit effort=…> is the joint's largest torque, a number ≥ 0"),
    ("nan-effort", lambda s: re.sub(r'effort="[^"]*"', 'effort="nan"', s, count=1),
     "joint 'joint1' of nan-effort.urdf: its <limit effort=…> is the joint's largest torque"),
    ("not-a-robot", lambda s: s.replace("<robot", "<model").replace("</robot>", "</model>"),
     "is not a URDF robot (its root element is <model>, not <robot>)"),
    ("no-parent", lambda s: s.replace('<parent link="base_link"/>', '<parent link="nowhere"/>', 1),
     "joint 'joint1' of no-parent.urdf: its <parent link=…> is 'nowhere', not one of its links"),
    ("no-inertia", lambda s: re.sub(r"<inertia [^>]*/>", "", s, count=1),
     "link 'link1' of no-inertia.urdf: an <inertial> needs <mass value=…> and <inertia>"),
    ("twice", lambda s: s.replace('<link name="link1">', '<link name="link1"/><link name="link1">', 1),
     "twice.urdf has two links named 'link1'"),
]  # fmt: skip


@pytest.mark.parametrize(("case", "edit", "says"), URDF, ids=[c[0] for c in URDF])
def test_a_bad_urdf_names_the_joint_or_link(tmp_path, case, edit, says):
    from elsync.plants.arm import model_file

    path = tmp_path / f"{case}.urdf"
    path.write_text(edit(model_file("planar2.urdf").read_text()))
    plant = {"model": "urdf", "urdf": str(path), "base": "nope" if case == "no-such-base" else "base_link",
             "tip": "tool", "outputs": ["x", "z"]}  # fmt: skip
    with pytest.raises(InputError) as info:
        elsync.load_scenario("robot/planar-nominal", {"follower.plant": plant})
    assert "scenario field 'follower.plant'" in str(info.value) and says in str(info.value)


def test_a_scenario_file_with_a_byte_order_mark_is_read(tmp_path):
    (tmp_path / "bom.toml").write_bytes('\ufeffextends = "paper/nominal"\nt_end = 3.0\n'.encode())
    assert elsync.load_scenario(tmp_path / "bom.toml").t_end == 3.0


def test_a_relative_extends_falls_back_to_the_working_directory(tmp_path, monkeypatch):
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "base.toml").write_text(
        'extends = "paper/nominal"\nt_end = 3.0\nsteady_window = [1.0, 3.0]\n')
    (tmp_path / "configs" / "child.toml").write_text('extends = "configs/base.toml"\n')  # from the working directory
    monkeypatch.chdir(tmp_path)
    assert elsync.load_scenario("configs/child.toml").t_end == 3.0


def test_a_diverging_replay_keeps_the_sweeps_record_and_a_run_keeps_other_files(tmp_path):
    folder = tmp_path / "runs" / "kinematic-s0-x"
    folder.mkdir(parents=True)
    record = {"run_id": "kinematic-s0-x", "scenario_source": "paper/nominal", "scheme": "kinematic", "seed": 0,
              "overrides": {"schemes.kinematic.gains.Kp": 1e12, "t_end": 2.0, "steady_window": [1.0, 2.0]}}
    (folder / "metrics.json").write_text(json.dumps(record))
    res = runner.invoke(app, ["replay", str(folder)])
    assert res.exit_code == 2 and (folder / "metrics.json").is_file() and (folder / "result.partial.nc").is_file()
    out = tmp_path / "run"
    out.mkdir()
    (out / "errors_draft.png").write_text("mine")
    res = runner.invoke(app, ["run", "paper/nominal", "--out", str(out), *SHORT])
    assert res.exit_code == 0 and (out / "errors_draft.png").read_text() == "mine"


def test_a_sweep_failure_is_run_again_once_its_scenario_changed(tmp_path):
    from elsync.sweeps import sweep

    scenario = tmp_path / "s.toml"
    scenario.write_text('extends = "paper/nominal"\nt_end = 2.0\nsteady_window = [1.0, 2.0]\n'
                        '[schemes.kinematic.gains]\nKp = 1e12\n')  # fmt: skip
    first = sweep(str(scenario), "kinematic", tmp_path / "sw", workers=1)
    assert len(first["failures"]) == 1
    assert sweep(str(scenario), "kinematic", tmp_path / "sw", workers=1)["ran"] == 0  # not retried
    scenario.write_text(scenario.read_text().replace("1e12", "20.0"))  # fixed
    fixed = sweep(str(scenario), "kinematic", tmp_path / "sw", workers=1)
    assert fixed["ran"] == 1 and fixed["finished"] == 1 and not fixed["failures"]


def test_a_refused_step_changes_nothing():
    f = elsync.Follower("paper/nominal", "kinematic", max_dropouts=2)
    f.step(0.0, [0.0, 0.0, 0.0], [-1.5, 1.0, -0.04], [0.2, 0.0, 0.0])
    before = f.state()
    for _ in range(3):  # the same refused sample, retried
        with pytest.raises(InputError):
            f.step(0.01, None, [1e308] * 3, [1e308] * 3)
    after = f.state()
    assert all(np.array_equal(after[k], before[k]) for k in ("observer", "last_y")) and after["t"] == before["t"]
    assert f.dropouts == 0
    f.restore(f.state())  # what state() gives, restore() takes


def test_a_grid_over_a_vector_runs_and_keeps_every_run(tmp_path, monkeypatch):
    """A grid's values may be vectors (gains per DOF, an initial state): the sweep ran none of them
    (a list as a dict key) and run_batch lost every run it had computed (a list as a coordinate)."""
    from elsync.sweeps import sweep

    x0s = [[-1.5, 1.0, -0.04], [-1.0, 0.5, 0.0]]
    short = {"t_end": [2.0], "steady_window": [[1.0, 2.0]]}
    ds = elsync.run_batch("paper/nominal", "kinematic", grid={"follower.x0": x0s, **short})
    np.testing.assert_array_equal(ds["follower.x0"].values, x0s)  # one row of components a run
    one = elsync.run_metrics("paper/nominal", "kinematic", 0, t_end=2.0, steady_window=[1.0, 2.0],
                             **{"follower.x0": x0s[1]})  # fmt: skip
    assert ds.coordination_error_region.values[1] == one["coordination_error_region"]
    for given in (np.array(x0s), [np.array(x) for x in x0s]):  # numpy's, as a whole or per value
        again = elsync.run_batch("paper/nominal", "kinematic", grid={"follower.x0": given, **short})
        np.testing.assert_array_equal(again["follower.x0"].values, x0s)
    scenario = tmp_path / "s.toml"
    scenario.write_text('extends = "paper/nominal"\nt_end = 2.0\nsteady_window = [1.0, 2.0]\n')
    monkeypatch.chdir(tmp_path)  # (the scenario named relative to here)
    # (numpy's numbers inside a vector: a sweep's JSON records refused them, raw)
    done = sweep("s.toml", "kinematic", tmp_path / "sw", grid={"follower.x0": [list(np.array(x)) for x in x0s]},
                 workers=1)  # fmt: skip
    assert done["finished"] == 2 and not done["failures"] and Path(done["figure"]).is_file()
    runs = sorted((tmp_path / "sw" / "runs").iterdir())
    monkeypatch.chdir("/")  # a replay from elsewhere finds the scenario file the sweep named relatively
    res = runner.invoke(app, ["replay", str(runs[0])])
    assert res.exit_code == 0, res.output
    assert (runs[0] / "result.nc").is_file()
    other = tmp_path / "other"  # ... and not another file of the same name where it is replayed
    other.mkdir()
    (other / "s.toml").write_text('extends = "paper/nominal"\nt_end = 1.0\nsteady_window = [0.5, 1.0]\n')
    monkeypatch.chdir(other)
    res = runner.invoke(app, ["replay", str(runs[1])])
    assert res.exit_code == 0, res.output
    import xarray as xr

    with xr.open_dataset(runs[1] / "result.nc") as ds:
        assert float(ds.time[-1]) == 2.0
    # the file edited since the sweep: the replay is kept, and said not to be the sweep's run
    scenario.write_text(scenario.read_text() + "[schemes.kinematic.gains]\nKp = 20.0\n")
    res = runner.invoke(app, ["replay", str(runs[0])])
    assert res.exit_code == 1 and (runs[0] / "result.nc").is_file()
    said = " ".join(res.output.split())
    assert "does not reproduce the sweep's record" in said and re.search(r"\(\w+: \S+ now, \S+ recorded\)", said), said


def test_a_failed_sweep_run_replays_to_its_partial_run(tmp_path):
    folder = tmp_path / "runs" / "kinematic-s0-x"
    folder.mkdir(parents=True)
    record = {"run_id": "kinematic-s0-x", "scenario_source": "paper/nominal", "scheme": "kinematic", "seed": 0,
              "overrides": {"schemes.kinematic.gains.Kp": 1e12, "t_end": 2.0, "steady_window": [1.0, 2.0]},
              "reason": "SimulationDiverged: …"}
    (folder / "failed.json").write_text(json.dumps(record))
    res = runner.invoke(app, ["replay", str(folder)])
    assert res.exit_code == 2 and "diverged at t =" in res.output
    assert (folder / "result.partial.nc").is_file() and (folder / "failed.json").is_file()


def test_a_run_s_scenario_with_control_characters_reads_back(tmp_path):
    """The scenario a run carries is TOML: a newline or a tab in a string (a description of
    several lines) made it unreadable, and every figure and metric of that run with it."""
    from elsync.analysis.metrics import run_scenario

    text = 'extends = "paper/nominal"\nt_end = 2.0\nsteady_window = [1.0, 2.0]\n'
    # (in the file: a newline, a tab, a backslash, quotes and a BEL, escaped)
    (tmp_path / "s.toml").write_text(text + 'description = """two\nlines\twith \\\\ and "quotes" \\u0007"""\n')
    ds = elsync.run(str(tmp_path / "s.toml"))
    sc = elsync.load_scenario(tmp_path / "s.toml")
    assert run_scenario(ds).description == sc.description
    assert elsync.metrics(ds)["coordination_error_region"] > 0


def test_the_metrics_of_a_diverged_run_s_partial_data_say_so():
    with pytest.raises(elsync.errors.SimulationDiverged) as caught:
        elsync.run("paper/nominal", t_end=5.0, dt=1.0)
    with pytest.raises(InputError, match=r"ends at t = 1 s, before the end of its steady window \[2.5, 5\] s"):
        elsync.metrics(caught.value.partial)


def test_a_run_that_ends_short_of_its_window_by_rounding_alone_is_measured():
    # t = k dt with dt = 0.03333333333: the last sample 99.99999999, 1e-8 short of t_end = 100
    ds = elsync.run("paper/nominal", t_end=100.0, dt=0.03333333333)
    assert ds.time.values[-1] < 100.0 - 5e-9
    assert elsync.metrics(ds)["coordination_error_region"] > 0


def test_an_output_folder_that_would_lose_the_run_is_refused_before_it(tmp_path):
    (tmp_path / "o1" / "result.nc").mkdir(parents=True)
    res = runner.invoke(app, ["run", "paper/nominal", "--out", str(tmp_path / "o1"), *SHORT])
    assert res.exit_code == 2 and "holds a folder where this command writes a file (result.nc)" in res.output
    (tmp_path / "o2").mkdir()
    (tmp_path / "o2" / "metrics.json").write_text('{"followers": 5}')  # a damaged record of an earlier run
    res = runner.invoke(app, ["run", "paper/nominal", "--out", str(tmp_path / "o2"), *SHORT])
    assert res.exit_code == 0 and (tmp_path / "o2" / "result.nc").is_file()
    (tmp_path / "a_file").write_text("not a folder")  # an animation's folder that is a file: said before drawing
    res = runner.invoke(app, ["animate", str(tmp_path / "o2"), "--out", str(tmp_path / "a_file" / "x.gif")])
    assert res.exit_code == 2 and f"--out: {tmp_path / 'a_file'} is a file, not a folder" in _norm(res.output)

    import subprocess  # (a process of its own: this one has the loop compiled already)

    code = "import sys; from elsync.cli import main; sys.argv = ['elsync', *sys.argv[1:]]; main()"
    env = {**__import__("os").environ, "ELSYNC_CACHE_DIR": str(tmp_path / "a_file")}
    res = subprocess.run([sys.executable, "-c", code, "run", "paper/nominal", "--out", str(tmp_path / "o3"), *SHORT],
                         capture_output=True, text=True, env=env)  # fmt: skip
    assert res.returncode == 2 and "ELSYNC_CACHE_DIR: cannot make the folder" in _norm(res.stdout + res.stderr)


def test_a_divergence_names_its_follower_and_what_had_grown_most(tmp_path):
    """The first non-finite signal is often a symptom (a measurement after a force of 1e300): the
    message adds what was largest the step before, and whose, in a loop of several followers."""
    with pytest.raises(elsync.errors.SimulationDiverged) as caught:
        elsync.run("paper/nominal", t_end=2.0, steady_window=[1.0, 2.0], **{"schemes.kinematic.gains.Kp": 1e300})
    assert "at t = 0 s the largest was 'tau', 1.54e+300" in str(caught.value)
    (tmp_path / "multi.toml").write_text(
        'extends = "paper/nominal"\nt_end = 2.0\nsteady_window = [1.0, 2.0]\n'
        '[[followers]]\nname = "port"\nseparation = -5.0\n'
        '[[followers]]\nname = "star"\nseparation = 5.0\nscheme = "kinematic"\n'
        '[followers.gains]\nL1 = 0.66\nL2 = 1.1\nlam = 1.4\nKp = 1e12\nKd = 7.1\n')  # fmt: skip
    with pytest.raises(elsync.errors.SimulationDiverged) as caught:
        elsync.run(str(tmp_path / "multi.toml"))
    assert "signal 'tau' became non-finite (follower star); at t = 0 s the largest was 'tau' (follower star)" in str(
        caught.value)
