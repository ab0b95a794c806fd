"""Batch runs and Dask sweeps: a real scheduler on loopback, and a sweep killed mid-way."""

import json
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import elsync
from elsync._files import write_json
from elsync.batch import parse_grid, run_batch
from elsync.cli import app
from elsync.errors import InputError
from elsync.sim.cf import per_dof
from elsync.sweeps import Task, tasks_for

ELSYNC = str(Path(sys.executable).with_name("elsync"))


def test_batch_collects_metrics_along_run_dimension():
    grid = {"schemes.kinematic.gains.Kp": [10.0, 40.0], "t_end": [30.0]}
    ds = run_batch("paper/noise", "kinematic", seeds=2, grid=grid)
    assert ds.sizes == {"run": 4, "dof": 3}
    assert list(ds["schemes.kinematic.gains.Kp"].values) == [10.0, 10.0, 40.0, 40.0]
    assert list(ds.seed.values) == [0, 1, 0, 1]
    assert "time" not in ds.dims  # metrics only by default
    one = elsync.run("paper/noise", scheme="kinematic", seed=1, t_end=30.0, **{"schemes.kinematic.gains.Kp": 40.0})
    e = (per_dof(one, "follower_position") - per_dof(one, "coordination_target")).sel(time=slice(20, 30))
    np.testing.assert_array_equal(ds.coordination_error_bound.values[3], np.abs(e).max("time").values)
    stiff, soft = ds.coordination_error_region.values[2:], ds.coordination_error_region.values[:2]
    assert np.all(stiff < soft)  # a stiffer follower loop, a smaller region
    full = run_batch("paper/nominal", "dynamic", seeds=[3], grid={"t_end": [10.0]}, signals=True)
    assert per_dof(full, "tau").dims == ("run", "time", "dof")


def test_grid_parsing_and_run_ids():
    assert parse_grid(["a.b=1,2.5,true"]) == {"a.b": [1, 2.5, True]}
    with pytest.raises(InputError, match="--grid expects KEY=V1,V2"):
        parse_grid(["novalue"])
    tasks = tasks_for("paper/nominal", "dynamic", 2, {"t_end": [10.0, 20.0]})
    assert len({t.run_id for t in tasks}) == 4
    assert Task("paper/nominal", "dynamic", 1, (("t_end", 10.0),)).run_id == tasks[1].run_id


def test_a_scenario_file_edited_between_two_sweeps_is_run_again(tmp_path, monkeypatch):
    """A sweep resumed into its folder after its scenario file changed took the earlier file's
    records for its own (1 skipped, the old numbers in its summary): a record keeps the content
    of the file (and of the files it extends) it ran, and one of other content runs again; a
    record that kept none (a packaged scenario's, or an earlier elsync's) stands."""
    from elsync.sweeps import file_content, pending

    monkeypatch.chdir(tmp_path)
    (tmp_path / "base.toml").write_text('extends = "paper/nominal"\nt_end = 2\n')
    (tmp_path / "e.toml").write_text('extends = "base.toml"\n')
    first = tasks_for("e.toml", "kinematic", 1, None)
    record = tmp_path / "sw" / "runs" / first[0].run_id / "metrics.json"
    write_json(record, {"run_id": first[0].run_id, "scenario_content": first[0].content})
    assert pending(first, tmp_path / "sw")[1] == 1  # (resumed as it was: skipped)
    (tmp_path / "base.toml").write_text('extends = "paper/nominal"\nt_end = 2\n[schemes.kinematic.gains]\nKp = 5.0\n')
    edited = tasks_for("e.toml", "kinematic", 1, None)  # (the file it extends edited)
    assert edited[0].run_id == first[0].run_id and edited[0].content != first[0].content
    assert pending(edited, tmp_path / "sw")[1] == 0
    write_json(record, {"run_id": first[0].run_id})  # (an earlier elsync's record: no content kept)
    assert pending(edited, tmp_path / "sw")[1] == 1
    assert file_content("paper/nominal") == "" == tasks_for("paper/nominal", "kinematic", 1, None)[0].content

def test_sweep_on_a_running_scheduler_with_two_workers(tmp_path):
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster, Client(cluster) as client:  # fmt: skip
        assert len(client.scheduler_info()["workers"]) == 2
        res = CliRunner().invoke(app, ["sweep", "paper/noise", "--scheme", "dynamic", "--seeds", "3",
                                       "--grid", "t_end=10,20", "--scheduler", cluster.scheduler_address,
                                       "--out", str(tmp_path)])  # fmt: skip
        assert res.exit_code == 0, res.output
        # off a terminal: one line per phase, the cluster's among them
        assert "connecting to the Dask scheduler of --scheduler" in res.output
        assert "reading 6 records, writing the summary and the figure" in res.output
        worker_pids = set(client.run(os.getpid).values())
    records = [json.loads(p.read_text()) for p in sorted(tmp_path.glob("runs/*/metrics.json"))]
    assert len(records) == 6 and {r["seed"] for r in records} == {0, 1, 2}
    assert sorted({r["overrides"]["t_end"] for r in records}) == [10.0, 20.0]
    assert {r["worker_pid"] for r in records} <= worker_pids and os.getpid() not in worker_pids
    rec = records[0]
    replay = elsync.run(rec["scenario_source"], scheme=rec["scheme"], seed=rec["seed"], **rec["overrides"])
    from elsync.analysis.metrics import coordination_metrics
    from elsync.scenario import load_scenario

    sc = load_scenario(rec["scenario_source"], rec["overrides"])
    assert coordination_metrics(replay, sc, rec["scheme"], rec["seed"])["tau_rms"] == rec["tau_rms"]
    assert (tmp_path / "summary.csv").exists() and (tmp_path / "sweep.png").exists()


CHURN = """
import resource, numpy as np
from elsync.sweeps import tune_malloc
def churn():  # page faults of 100 arrays of 1 MiB, each written and freed
    f = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(100):
        a = np.ones(1 << 17)
        del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f
before = churn()
took = tune_malloc()
churn()
print(before, churn(), int(took), resource.getpagesize())
"""


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")
def test_a_worker_under_dask_s_trim_threshold_reuses_freed_arrays_once_tuned():
    """Dask starts its workers with MALLOC_TRIM_THRESHOLD_=65536, which fixes glibc's mmap
    threshold too: each array of a run was a fresh mapping, faulted in page by page;
    ``tune_malloc`` makes a freed array's pages the next one's."""
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}
    before, after, took, page = map(int, subprocess.run([sys.executable, "-c", CHURN], env=env, capture_output=True,
                                                        text=True, check=True).stdout.split())  # fmt: skip
    if not took:  # (an allocator preloaded in glibc's place)
        pytest.skip("mallopt refused the thresholds")
    assert before > 0.8 * 100 * (1 << 20) // page  # (each array's pages, every time)
    assert after < before / 20


def test_a_findings_match_and_a_sweep_s_batch_tune_malloc_first(monkeypatch, tmp_path):
    """``tune_malloc`` is the first thing each task the project sends to a worker does: a
    sweep's batch (``execute``) and a findings match."""
    from elsync import findings, sweeps

    calls = []
    monkeypatch.setattr(sweeps, "tune_malloc", lambda: calls.append(1))
    answer = findings.match_pair(findings.Pair(0, {"nope": 1.0}, {}), str(tmp_path))  # (fails at once)
    assert "the match failed" in answer["unmatched"] and calls == [1]
    assert sweeps.execute([], str(tmp_path)) == [] and calls == [1, 1]


def test_run_tasks_on_an_executor_runs_each_batch_once_and_cancels_the_rest_on_an_error(monkeypatch, tmp_path):
    """``run_tasks`` on a ``concurrent.futures`` executor (the study's findings): every task in one
    batch or another, at most ``WINDOW`` batches a worker in flight; a batch that raises stops it
    with that error, the batches not begun cancelled."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    from elsync import sweeps

    tasks = [Task("paper/nominal", "kinematic", seed, ()) for seed in range(500)]  # (10 batches of 50)
    batches, outstanding = [], []

    class Counting(ThreadPoolExecutor):
        def submit(self, fn, *args, **kwargs):  # (the futures not yet done when one more goes in)
            outstanding.append(sum(not f.done() for f in futures))
            futures.append(super().submit(fn, *args, **kwargs))
            return futures[-1]

    def execute(batch, out, lanes=None):
        time.sleep(0.002)
        batches.append([t.seed for t in batch])
        return [t.run_id for t in batch]

    monkeypatch.setattr(sweeps, "execute", execute)
    seen, futures = [], []
    with Counting(1) as pool:
        sweeps.run_tasks(pool, tasks, tmp_path, progress=seen.append, workers=1)
    assert sorted(s for b in batches for s in b) == list(range(500)) and len(batches) > 2 * sweeps.WINDOW
    assert seen[-1] == 500 and seen == sorted(seen) and max(outstanding) < sweeps.WINDOW

    started, release = [], threading.Event()

    def failing(batch, out, lanes=None):
        started.append(batch[0].seed)
        if batch[0].seed == 0:
            raise RuntimeError("the first batch fails")
        release.wait(10)
        return []

    monkeypatch.setattr(sweeps, "execute", failing)
    with ThreadPoolExecutor(1) as pool:
        with pytest.raises(RuntimeError, match="the first batch fails"):
            sweeps.run_tasks(pool, tasks, tmp_path, workers=1)
        release.set()
    assert len(started) <= 2  # (the first, and the one the thread took before the cancel)


def _until_records(proc: subprocess.Popen, out: Path, count: int) -> None:
    """Wait until the sweep ``proc`` has written ``count`` run records under ``out``."""
    deadline = time.monotonic() + 120
    while len(list(out.glob("runs/*/metrics.json"))) < count:
        assert proc.poll() is None, "sweep finished before it could be stopped"
        assert time.monotonic() < deadline, "sweep made no progress"
        time.sleep(0.05)


def test_killed_sweep_resumes_with_every_run_exactly_once(tmp_path):
    cmd = [ELSYNC, "sweep", "paper/nominal", "--seeds", "400", "--out", str(tmp_path), "--workers", "2"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _until_records(proc, tmp_path, 20)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    before = len(list(tmp_path.glob("runs/*/metrics.json")))
    assert 20 <= before < 400
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    said = " ".join(res.stdout.split())
    assert f"{400 - before} ran, {before} skipped" in said, said
    files = list(tmp_path.glob("runs/*/metrics.json"))
    ids = [json.loads(p.read_text())["run_id"] for p in files]
    assert len(ids) == 400 and len(set(ids)) == 400
    assert sorted(json.loads(p.read_text())["seed"] for p in files) == list(range(400))


def test_ctrl_c_stops_a_sweep_in_one_line_and_its_workers_with_it(tmp_path):
    """Ctrl-C goes to the terminal's whole process group: the Dask nannies and workers printed
    35–94 lines of KeyboardInterrupt tracebacks beside the command's one line. They ignore it
    now; the command stops them, says so in one line and exits 130."""
    cmd = [ELSYNC, "sweep", "paper/nominal", "--seeds", "400", "--out", str(tmp_path), "--workers", "2"]
    # (Ctrl-C as a terminal's: a test run in the background, where the shell made SIGINT ignored
    # and every child inherits that, would interrupt nothing)
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # noqa: PLW1509
    try:
        _until_records(proc, tmp_path, 10)
        os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and "interrupted" in out, out
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out
    with pytest.raises(ProcessLookupError):  # (no process of its group left behind)
        for _ in range(100):
            os.killpg(proc.pid, 0)
            time.sleep(0.1)


def test_the_streamed_summary_is_pandas_groupby_of_the_records(tmp_path):
    """The summary read a grid point at a time from disk equals a pandas groupby of all the
    records in memory (median and linear 5 / 95 % quantiles, NaN left out, counted apart), a
    missing record and an older record lacking a metric included."""
    import pandas as pd

    from elsync._files import write_json
    from elsync.analysis.metrics import PER_DOF, SCALAR
    from elsync.sweeps import summarize_records, summarize_sweep

    rng = np.random.default_rng(5)
    tasks = tasks_for("paper/noise", "kinematic", 7, {"t_end": [10.0, 20.0]})
    records = []
    for i, t in enumerate(tasks):
        if i == 3:
            continue  # (never finished)
        r = {"scenario": "paper/noise", "scheme": "kinematic", "seed": t.seed, "overrides": dict(t.overrides),
             "dof": ["x", "y", "psi"]}  # fmt: skip
        r |= {m: rng.normal(size=3).tolist() for m in PER_DOF} | {m: float(rng.normal()) for m in SCALAR}
        if i == 5:
            r["tau_rms"] = [float("nan")] * 3
        if i == 9:
            del r["settling_time"]  # (a record of an earlier elsync)
        write_json(tmp_path / "runs" / t.run_id / "metrics.json", r)
        records.append(r)
    summary, seen = summarize_records(tasks, tmp_path, ["t_end"])
    assert seen.count == len(records) == 13 and seen.scenario == "paper/noise"
    long = []
    for r in records:
        for m in PER_DOF:
            long += [{"t_end": r["overrides"]["t_end"], "metric": m, "dof": d, "value": v}
                     for d, v in zip(r["dof"], r[m], strict=True)]  # fmt: skip
        long += [{"t_end": r["overrides"]["t_end"], "metric": m, "dof": "norm", "value": r.get(m, np.nan)}
                 for m in SCALAR]  # fmt: skip
    g = pd.DataFrame(long).groupby(["t_end", "metric", "dof"])["value"]
    oracle = g.agg(median="median", p05=lambda v: v.quantile(0.05), p95=lambda v: v.quantile(0.95),
                   n_seeds="count").reset_index()  # fmt: skip
    for got in (summary, summarize_sweep(records, ["t_end"])):
        merged = oracle.merge(got, on=["t_end", "metric", "dof"], suffixes=("", "_got"))
        assert len(merged) == len(oracle) == len(got) == 2 * (3 * len(PER_DOF) + len(SCALAR))
        for col in ("median", "p05", "p95", "n_seeds"):
            np.testing.assert_allclose(merged[col + "_got"], merged[col], rtol=1e-12, atol=0, err_msg=col)
    assert int(oracle.query("metric == 'settling_time' and t_end == 20.0").n_seeds.iloc[0]) == 6  # (9 is at 20 s)


def test_a_sweep_over_decades_is_drawn_on_a_log_axis():
    from elsync.sweeps import _log_spaced

    assert _log_spaced(np.array([0.1, 1.0, 10.0])) and _log_spaced(np.geomspace(2.0, 200.0, 7))
    assert not _log_spaced(np.arange(1.0, 12.0))  # evenly spaced over a decade: linear
    assert not _log_spaced(np.array([1.0, 2.0, 3.0])) and not _log_spaced(np.array([-1.0, 1.0, 10.0]))


def test_a_batch_with_a_diverging_point_names_it_and_keeps_the_runs_that_finished():
    """One grid point of three diverges: its error names the seed and the point (it named
    neither), and carries the other four runs' metrics (they were lost) and both failures."""
    from elsync.errors import SimulationDiverged

    grid = {"t_end": [2.0], "steady_window": [[1.0, 2.0]], "schemes.kinematic.gains.L1": [1.0, 1e4, 2.0]}
    with pytest.raises(SimulationDiverged) as info:
        run_batch("paper/nominal", "kinematic", seeds=2, grid=grid)
    said = str(info.value)
    assert said.startswith("run_batch: 2 of 6 runs failed; the first, seed 0 (") and "L1=10000.0" in said, said
    done = info.value.completed
    assert done.sizes["run"] == 4 and sorted(set(done["schemes.kinematic.gains.L1"].values)) == [1.0, 2.0]
    assert [(f["seed"], f["overrides"]["schemes.kinematic.gains.L1"]) for f in info.value.failures] == [
        (0, 1e4), (1, 1e4)]
    alone = run_batch("paper/nominal", "kinematic", seeds=2, grid={**grid, "schemes.kinematic.gains.L1": [2.0]})
    np.testing.assert_array_equal(done.coordination_error_region.values[2:], alone.coordination_error_region.values)
