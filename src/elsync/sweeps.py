"""Sweeps on Dask distributed: Monte Carlo over seeds × a grid over any scenario field.

Each run is a task (scenario, scheme, seed, overrides) with a stable run-id. The worker that
runs it writes ``DIR/runs/<run-id>/metrics.json`` atomically as soon as it finishes, so a sweep
killed at any moment loses nothing finished; running the same command again skips the runs
already on disk. A run that fails (it diverges, or its grid point is refused) is recorded as
``DIR/runs/<run-id>/failed.json`` with its reason: the sweep finishes, its summary counts and
names the failures, and a rerun does not retry them unless asked (``retry_failed``). Each worker
compiles its own closed loops (through the shared disk cache on one machine); nothing compiled
is shipped.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from elsync._arrays import is_whole
from elsync._files import atomic, read_record, write_json
from elsync.analysis.metrics import PER_DOF, SCALAR
from elsync.batch import check_grid_scheme, grid_points

BATCH = 50  # runs per Dask task at most
MAX_RUNS = 10**7  # a sweep's runs at most: its task list is held in memory (about 1 kB a run)


@dataclass(frozen=True)
class Task:
    """One run of a sweep. ``content``: :func:`file_content` of its scenario file (empty for a
    packaged scenario, which the package names), kept in its record: a record of other content
    is not this task's (the id names the file's path, not what it says)."""

    scenario: str
    scheme: str
    seed: int
    overrides: tuple[tuple[str, Any], ...] = ()
    content: str = ""

    @property
    def run_id(self) -> str:
        """``<scheme>-s<seed>-<hash of scenario (its name or path) and overrides>``: the same task, the same id."""
        key = json.dumps([self.scenario, self.scheme, self.seed, list(self.overrides)], sort_keys=True)
        return f"{self.scheme}-s{self.seed}-{hashlib.sha1(key.encode()).hexdigest()[:12]}"


def file_content(scenario: str) -> str:
    """A digest of a scenario file's bytes and of the files it extends (to a packaged scenario,
    which the package names), so that a sweep resumed after the file was edited runs it again
    instead of taking the earlier content's records for its own; "" for a packaged scenario."""
    import tomllib

    from elsync.scenario.schema import PACKAGES

    where, seen, h = Path(scenario), set(), hashlib.sha256()
    if where.suffix != ".toml" or not where.is_file():
        return ""
    while where.is_file() and where.resolve() not in seen and len(seen) <= 8:  # (the loader's own depth)
        seen.add(where.resolve())
        data = where.read_bytes()
        h.update(data)
        try:
            base = tomllib.loads(data.decode("utf-8-sig")).get("extends")
        except (tomllib.TOMLDecodeError, UnicodeDecodeError):
            break  # (the loader refuses it, in its own words)
        if not isinstance(base, str) or base.split("/")[0] in PACKAGES:
            break
        beside = where.parent / base  # (as the loader reads it: from the file's folder first)
        where = beside if beside.is_file() else Path(base)
    return h.hexdigest()[:16]


def tasks_for(scenario: str, scheme: str, seeds: int, grid: Mapping[str, Sequence[Any]] | None) -> list[Task]:
    content = file_content(scenario)
    return [Task(scenario, scheme, seed, tuple(sorted(point.items())), content)
            for point in grid_points(grid) for seed in range(seeds)]  # fmt: skip


_malloc_tuned: bool | None = None  # (whether glibc took the thresholds, once a process)


def tune_malloc() -> bool:
    """Large blocks reused in this process, not mapped afresh: glibc's mmap threshold at 32 MB
    (the ceiling of its own dynamic one, and the most glibc up to 2.34 accepts) and its trim
    threshold at 256 MB. Dask's nanny starts workers with ``MALLOC_TRIM_THRESHOLD_=65536``, which
    stops glibc from raising its mmap threshold: every array of a run (a few hundred kB each) then
    costs an mmap, page faults and a munmap (13 ms a run instead of 11; a findings match's runs,
    each recording every signal: 0.8 million page faults and 15 % of the workers' CPU). The first
    thing each task the project sends to a worker does, whatever started the worker; and
    ``elsync paper``'s process before it forks its helpers, where glibc's own thresholds (not
    Dask's) still mapped each run's dataset afresh: 0.4 million page faults fewer, 4 % of the
    study's time, for about 150 MB more at its peak (freed memory is kept for the next run).
    Returns whether glibc took both (False elsewhere: another C library or allocator, where
    nothing changes)."""
    global _malloc_tuned
    if _malloc_tuned is None:
        try:
            import ctypes

            libc = ctypes.CDLL(None)  # (the process's own C library)
            _malloc_tuned = bool(libc.mallopt(-3, 32 << 20)) & bool(libc.mallopt(-1, 256 << 20))  # M_MMAP_, M_TRIM_
        except (OSError, AttributeError, TypeError):  # (no such C library or call; Windows: no CDLL(None))
            _malloc_tuned = False
    return _malloc_tuned


def execute(tasks: list[Task], out: str, lanes: int | None = None) -> list[str]:
    """Run tasks, writing each run's metrics (or its failure) as soon as its lanes are done
    (called on a worker; a batch of tasks per Dask task keeps the scheduler's overhead per run
    small). Runs of one structure go ``lanes`` at a time in SIMD lanes (default: the worker's
    CPU's width)."""
    from elsync.analysis.metrics import run_metrics_many
    from elsync.scenario import load_scenario

    tune_malloc()
    scenarios: dict[tuple, Any] = {}
    runs, ran = [], []  # (ran: the tasks whose scenario loaded, in the order of runs)
    done = []

    def ident(task: Task) -> dict:
        where = Path(task.scenario)  # (a file named relative to where the sweep ran: replay finds it from anywhere)
        path = str(where.resolve()) if where.suffix == ".toml" and where.is_file() else None
        return {"run_id": task.run_id, "scenario_source": task.scenario, "scheme": task.scheme, "seed": task.seed,
                "overrides": dict(task.overrides), "scenario_file": path} | (
                    {"scenario_content": task.content} if task.content else {})  # fmt: skip

    def record(task: Task, result: dict | Exception) -> None:
        folder = Path(out) / "runs" / task.run_id
        if isinstance(result, Exception):  # a failed run is a record of its own, not the end of the sweep
            write_json(folder / "failed.json", ident(task) | {"reason": f"{type(result).__name__}: {result}",
                                                              "content": content_key(task),
                                                              "worker_pid": os.getpid()})  # fmt: skip
        else:
            (folder / "failed.json").unlink(missing_ok=True)  # (a retried failure that now ran)
            write_json(folder / "metrics.json", result | ident(task) | {"worker_pid": os.getpid()})
        done.append(task.run_id)

    for task in tasks:
        key = json.dumps([task.scenario, task.overrides], sort_keys=True, default=str)  # (a vector: a list)
        try:
            if key not in scenarios:
                scenarios[key] = load_scenario(task.scenario, dict(task.overrides))
        except Exception as exc:
            record(task, exc)
            continue
        runs.append((scenarios[key], task.scheme, task.seed))
        ran.append(task)
    run_metrics_many(runs, lanes=lanes, done=lambda i, result: record(ran[i], result))
    return done


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def finished(out: Path) -> dict[str, str | None]:
    """The runs with a readable metrics record: their scenario file's content as recorded (None:
    a packaged scenario's, or a record from before it was kept), by run-id."""
    found = {p.parent.name: read_record(p) for p in (out / "runs").glob("*/metrics.json")}
    return {k: r.get("scenario_content") for k, r in found.items() if r is not None}


def failed(out: Path) -> dict[str, dict]:
    """The runs recorded as failed, by run-id."""
    found = {p.parent.name: read_record(p) for p in (out / "runs").glob("*/failed.json")}
    return {k: v for k, v in found.items() if v is not None}


def content_key(task: Task) -> str:
    """What a run is made of beyond its id (which names the scenario by its source): the resolved
    scenario's text and elsync's source. A failure recorded from other content is run again."""
    from elsync.scenario import load_scenario
    from elsync.sim.compile import package_digest

    try:
        text = load_scenario(task.scenario, dict(task.overrides)).to_toml()
    except Exception as exc:  # (refused: its reason is the content)
        text = f"refused: {exc}"
    return hashlib.sha256(f"{text}|{package_digest()}".encode()).hexdigest()[:16]


def client_for(scheduler: str | None, workers: int):
    """A client of the cluster at ``scheduler``, or of a new local cluster of ``workers``
    single-threaded processes (its dashboard off)."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="10s"), None
        except ValueError as exc:  # (not an address: no port, an unknown protocol)
            from elsync.errors import InputError

            raise InputError(f"--scheduler {scheduler}: not a scheduler's address, such as tcp://HOST:8786 "
                             f"({exc})") from None
        except (OSError, TimeoutError) as exc:
            from elsync.errors import InputError

            raise InputError(f"--scheduler {scheduler}: no Dask scheduler answered within 10 s ({exc})") from None
    import logging
    import signal
    import threading

    # (its workers' own logs off below CRITICAL: a heartbeat that races the shutdown is not news;
    # its processes started with Ctrl-C ignored, which they keep: the terminal sends it to the
    # whole process group, and each nanny and worker printed its KeyboardInterrupt's traceback
    # while this process, which gets it too, stops them and says it in one line)
    main = threading.current_thread() is threading.main_thread()
    before = signal.getsignal(signal.SIGINT) if main else None
    if main:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, host="127.0.0.1", silence_logs=logging.CRITICAL)  # fmt: skip
    finally:
        if main:  # (a handler not set from Python reads as None: the default's)
            signal.signal(signal.SIGINT, signal.SIG_DFL if before is None else before)
    return Client(cluster), cluster


def pending(tasks: list[Task], out: Path, retry_failed: bool = False) -> tuple[list[Task], int, list[str]]:
    """``(todo, skipped, damaged)``: the tasks without a readable record under ``out`` (and not
    recorded as failed with the same content, unless ``retry_failed``), how many are skipped, and
    the run-ids whose metrics.json could not be read (they run again)."""
    recorded = failed(out)
    by_id = {t.run_id: t for t in tasks}
    still = {k for k, v in recorded.items() if k in by_id and v.get("content") == content_key(by_id[k])}
    ran = finished(out)
    # (a record of the file's earlier content is another task's: run again; none kept, accepted)
    current = {k for k, content in ran.items() if k not in by_id or content in (None, by_id[k].content)}
    done = current | (set() if retry_failed else still)
    damaged = [t.run_id for t in tasks if (out / "runs" / t.run_id / "metrics.json").exists()
               and t.run_id not in ran]  # fmt: skip
    todo = [t for t in tasks if t.run_id not in done]
    return todo, len(tasks) - len(todo), damaged


WINDOW = 4  # batches in flight per worker: enough to keep each busy, few enough that memory stays flat


def run_tasks(client, todo: list[Task], out: Path, progress: Callable[[int], None] | None = None,
              lanes: int | None = None, workers: int | None = None) -> None:
    """Run ``todo`` on ``client`` (a Dask client, or a ``concurrent.futures`` executor of
    ``workers`` processes) in batches (each worker writes every run's record as it finishes), at
    most :data:`WINDOW` batches per worker submitted at a time (the scheduler's and the client's
    memory then do not grow with the number of runs); ``progress(done)`` after each batch;
    ``lanes``: :func:`execute`'s. On an error or an interrupt an executor's batches not yet
    queued to its processes are cancelled."""
    local = isinstance(client, Executor)
    n_workers = max(1, workers or 1) if local else max(1, len(client.scheduler_info()["workers"]))
    size = max(1, min(BATCH, len(todo) // (4 * n_workers)))  # ≥ 4 batches per worker
    starts = iter(range(0, len(todo), size))
    target = str(Path(out).resolve())

    def submit(start: int):
        return submit_task(client, execute, todo[start : start + size], out=target, lanes=lanes)

    if local:
        running = _Completed()
    else:
        from distributed import as_completed

        running = as_completed()
    count = 0
    try:
        for _, start in zip(range(WINDOW * n_workers), starts, strict=False):
            running.add(submit(start))
        for fut in running:
            count += len(fut.result())
            if not local:
                fut.release()
            if (start := next(starts, None)) is not None:
                running.add(submit(start))
            if progress:
                progress(count)
    except BaseException:
        if local:
            running.cancel()
        raise


def submit_task(client, fn: Callable, *args: Any, **kwargs: Any):
    """``fn(*args, **kwargs)`` sent to ``client``, a Dask client or a ``concurrent.futures``
    executor: its future (to Dask as not pure: each call runs, none is taken for another's)."""
    if isinstance(client, Executor):
        return client.submit(fn, *args, **kwargs)
    return client.submit(fn, *args, pure=False, **kwargs)


class _Completed:
    """An executor's futures as they finish, more added as it goes (what ``distributed.as_completed``
    is for a Dask client's)."""

    def __init__(self) -> None:
        self.pending: set[Future] = set()
        self.ready: list[Future] = []

    def add(self, future: Future) -> None:
        self.pending.add(future)

    def __iter__(self) -> Iterator[Future]:
        while self.pending or self.ready:
            if not self.ready:
                done, self.pending = wait(self.pending, return_when=FIRST_COMPLETED)
                self.ready = list(done)
            yield self.ready.pop()

    def cancel(self) -> None:
        for future in self.pending:
            future.cancel()


def sweep(
    scenario: str,
    scheme: str,
    out: str | Path,
    seeds: int = 1,
    grid: Mapping[str, Sequence[Any]] | None = None,
    scheduler: str | None = None,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
    retry_failed: bool = False,
    status: Callable[[str], None] | None = None,
    lanes: int | None = None,
) -> dict:
    """Run every task not already on disk under ``out`` (nor recorded as failed, unless
    ``retry_failed``); then write the summary and figure of the runs that finished, and name
    the failures (``failures``: run-id → reason; also ``DIR/failures.csv``). ``progress(done,
    total)`` after each batch of runs; ``status(what)`` where no run advances (the cluster
    starting, the summary being written); ``lanes``: runs stepped together in SIMD lanes on each
    worker (default: its CPU's width; 1: one at a time; the numbers are the same)."""
    say = status or (lambda what: None)
    from elsync.errors import InputError
    from elsync.scenario import load_scenario
    from elsync.sim.lanes import check_lanes

    if lanes is not None:
        check_lanes(lanes)

    if not is_whole(seeds) or seeds < 1:
        raise InputError(f"seeds: a positive whole number of seeds a grid point, got {seeds!r}")
    if scheduler is None and (not is_whole(workers) or workers < 1):  # (0 workers: it waited for none forever)
        raise InputError(f"workers: a positive whole number of local Dask workers, got {workers!r}")
    if isinstance(scenario, Path):
        scenario = str(scenario)
    if not isinstance(scenario, str):  # (its records name the scenario, for replay and resuming)
        raise InputError(f"scenario: a packaged scenario's name or a TOML file's path, got a {type(scenario).__name__}"
                         " (a Scenario: write it with to_toml() and sweep the file)")  # fmt: skip
    from elsync import schemes

    schemes.get(scheme)  # (an unknown scheme refused by name, before a cluster starts to fail every run)
    sized = isinstance(grid, Mapping) and all(hasattr(v, "__len__") and not isinstance(v, str | bytes)
                                              for v in grid.values())  # fmt: skip
    # (counted, not built: 10⁸ points are 30 GB; a grid that is not one is refused by grid_points)
    points = math.prod(len(v) for v in grid.values()) if sized else len(grid_points(grid))
    if seeds * points > MAX_RUNS:
        raise InputError(f"seeds × grid points: {seeds} × {points} = {seeds * points} runs, more than a sweep takes "
                         f"({MAX_RUNS:.0e}: its task list alone would not fit in memory); split it")  # fmt: skip
    t0 = time.perf_counter()
    out = Path(out)
    if out.exists() and not out.is_dir():  # (before the runs: their records go under it)
        raise InputError(f"out: {out} is a file, not a folder")
    sc = load_scenario(scenario)
    if sc.followers and len(sc.followers) > 1:
        raise InputError(f"scenario {sc.name} has {len(sc.followers)} followers; a sweep takes scenarios of one")
    check_grid_scheme(grid, scheme)
    tasks = tasks_for(scenario, scheme, seeds, grid)
    todo, skipped, damaged = pending(tasks, out, retry_failed)
    worker_rss: list[float] = []
    if todo:
        say("connecting to the Dask scheduler of --scheduler" if scheduler else f"starting a local Dask cluster of "
            f"{workers} worker{'s' if workers > 1 else ''}")  # fmt: skip
        client, cluster = client_for(scheduler, workers)
        say(f"running {len(todo)} runs ({skipped} already done)")
        try:
            run_tasks(client, todo, out, lambda i: progress(skipped + i, len(tasks)) if progress else None,
                      lanes=lanes)
            worker_rss = list(client.run(_peak_rss_mb).values())
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    t1 = time.perf_counter()
    say(f"reading {len(tasks)} records, writing the summary and the figure")
    summary, seen = summarize_records(tasks, out, list(grid or {}))
    ids = {t.run_id for t in tasks}
    failures = {k: {"seed": v.get("seed"), "overrides": v.get("overrides", {}), "reason": v.get("reason", "")}
                for k, v in failed(out).items() if k in ids}  # fmt: skip
    with atomic(out / "failures.csv") as tmp:
        pd.DataFrame([{"run_id": k, **v} for k, v in failures.items()],
                     columns=["run_id", "seed", "overrides", "reason"]).to_csv(tmp, index=False)
    summary_path, figure = out / "summary.csv", None
    if seen.count:
        with atomic(summary_path) as tmp:
            summary.to_csv(tmp, index=False)
        figure = sweep_figure(seen, list(grid or {}), out / "sweep.png")
    else:  # no run finished: an earlier sweep's summary would read as this one's
        for stale in (summary_path, out / "sweep.png", out / "sweep.svg"):
            stale.unlink(missing_ok=True)
    return {"total": len(tasks), "ran": len(todo), "skipped": skipped,
            "summary": str(summary_path) if seen.count else None, "figure": str(figure) if figure else None,
            "failures": failures, "damaged": damaged,
            "finished": seen.count, "client_peak_rss_mb": _peak_rss_mb(),
            "run_s": t1 - t0, "summary_s": time.perf_counter() - t1,
            "worker_peak_rss_mb": max(worker_rss, default=0.0)}  # fmt: skip


def summarize_sweep(records: list[dict], grid_keys: list[str]) -> pd.DataFrame:
    """Per grid point and metric (per DOF): median and 5 / 95 % quantiles over seeds, of records
    in memory (:func:`summarize_records` reads a sweep's from disk, a grid point at a time)."""
    rows = []
    for point, group in _by_point(records, grid_keys):
        rows += _point_rows(point, grid_keys, _values(group), group[0]["dof"])
    return pd.DataFrame(rows)


@dataclass
class Seen:
    """What a sweep's figure needs of its finished runs: each one's error region and first grid
    value, and the first record's scenario and scheme (not the records: 10⁵ of them are a few GB)."""

    count: int = 0
    region: list = field(default_factory=list)
    key_value: list = field(default_factory=list)
    scenario: str = ""
    scheme: str = ""


def summarize_records(tasks: list[Task], out: Path, grid_keys: list[str]) -> tuple[pd.DataFrame, Seen]:
    """:func:`summarize_sweep` of the runs of ``tasks`` on disk, reading one grid point's records at
    a time and keeping only their numbers (the client's memory does not grow with the grid)."""
    import itertools

    rows, seen = [], Seen()
    for overrides, items in itertools.groupby(tasks, key=lambda t: t.overrides):  # (tasks come point by point)
        group, point, table, dof, filled = list(items), dict(overrides), None, None, 0
        for t in group:
            r = read_record(out / "runs" / t.run_id / "metrics.json")
            if r is None:
                continue
            if table is None:  # (one float array per point: 10⁵ seeds' numbers are 24 MB, their records GBs)
                dof = r["dof"]
                table = np.empty((len(group), len(PER_DOF) * len(dof) + len(SCALAR)))
                seen.scenario, seen.scheme = seen.scenario or r["scenario"], seen.scheme or r["scheme"]
            table[filled] = _row_values(r, len(dof))
            filled += 1
            seen.count += 1
            seen.region.append(r["coordination_error_region"])
            seen.key_value.append(point[grid_keys[0]] if grid_keys else np.nan)
        if table is not None:
            rows += _point_rows(point, grid_keys, table[:filled], dof)
    return pd.DataFrame(rows), seen


def _row_values(r: dict, n: int) -> list[float]:
    """A record's numbers, the per-DOF metrics' first (an older record's missing metric: NaN)."""
    out = [float(v) for m in PER_DOF for v in r.get(m, [np.nan] * n)]
    return out + [float(r.get(m, np.nan)) for m in SCALAR]


def _values(records: list[dict]) -> np.ndarray:
    return np.array([_row_values(r, len(records[0]["dof"])) for r in records], dtype=float)


def _by_point(records: list[dict], grid_keys: list[str]):
    points: dict[str, tuple[dict, list[dict]]] = {}
    for r in records:
        point = {k: r["overrides"][k] for k in grid_keys}
        points.setdefault(json.dumps(list(point.values())), (point, []))[1].append(r)  # (a vector's value: a list)
    return list(points.values())


def _point_rows(point: dict, grid_keys: list[str], values: np.ndarray, dof: list[str]) -> list[dict]:
    """The summary rows of one grid point from its runs' :func:`_row_values` (runs × columns):
    NaN left out of each statistic, as pandas does."""
    import warnings

    names = [(m, d) for m in PER_DOF for d in dof] + [(m, "norm") for m in SCALAR]
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # (a column of NaN only: NaN statistics)
        median = np.nanmedian(values, axis=0)
        p05, p95 = np.nanquantile(values, [0.05, 0.95], axis=0)
    count = (~np.isnan(values)).sum(axis=0)
    for j, (metric, d) in enumerate(names):
        rows.append({**{k: point[k] for k in grid_keys}, "metric": metric, "dof": d, "median": median[j],
                     "p05": p05[j], "p95": p95[j], "n_seeds": int(count[j])})  # fmt: skip
    return rows


def _log_spaced(levels: np.ndarray) -> bool:
    """Three values or more, all positive, over a decade or more, their ratios nearer constant
    than their differences."""
    if len(levels) < 3 or levels.min() <= 0 or levels.max() < 10 * levels.min():
        return False
    steps, ratios = np.diff(levels), np.diff(np.log(levels))
    return float(np.std(ratios) / np.mean(ratios)) < float(np.std(steps) / np.mean(steps))


def sweep_figure(seen: Seen, grid_keys: list[str], path: Path) -> Path:
    """The error region against the first grid key (median and 5–95 % band over seeds), or its
    distribution over seeds when there is no grid."""
    from elsync.report.figures import new_figure, save_figure

    region = np.array(seen.region, dtype=float)
    fig = new_figure(figsize=(7, 4.5))
    ax = fig.subplots()
    if grid_keys:
        key = grid_keys[0]
        values = seen.key_value
        vector = not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
        if vector:  # (a vector's values, gains per DOF or an initial state: one place each, in their order)
            texts = list(dict.fromkeys(json.dumps(v) for v in values))
            xs = np.array([texts.index(json.dumps(v)) for v in values], dtype=float)
        else:
            xs = np.array(values, dtype=float)
        levels = np.unique(xs)
        med = [np.median(region[xs == v]) for v in levels]
        lo = [np.quantile(region[xs == v], 0.05) for v in levels]
        hi = [np.quantile(region[xs == v], 0.95) for v in levels]
        ax.fill_between(levels, lo, hi, alpha=0.3, label="5–95 % over seeds and other grid keys")
        ax.plot(levels, med, "o-", label="median")
        ax.set(xlabel=key, ylabel="coordination error region [m]")
        if not vector and _log_spaced(levels):  # (a gain over decades: 0.1, 1, 10 evenly, not crowded left)
            ax.set_xscale("log")
        if vector:
            ax.set_xticks(levels, texts, rotation=20 if len(texts) > 3 else 0, fontsize=8)
        ax.legend()
    else:
        ax.hist(region, bins=min(40, max(5, len(region) // 5)))
        ax.set(xlabel="coordination error region [m]", ylabel="runs")
    ax.set_title(f"{seen.scenario} · {seen.scheme} · {seen.count} runs")
    return save_figure(fig, path)
