"""The main job, ``elsync paper``: the study's runs, its figures and its report."""

from __future__ import annotations

import shutil
import threading
import time
from collections.abc import Callable
from pathlib import Path

from elsync._files import atomic, read_record, write_json, write_text
from elsync._processes import helper_pool, stop_processes
from elsync.analysis.metrics import follower_metrics
from elsync.errors import ElsyncError, InputError
from elsync.report import robot as robot_report
from elsync.report.figures import formation_figure
from elsync.report.paper import baseline_figure, coordination_errors, write_figures, write_report
from elsync.scenario import load_scenario
from elsync.sim.run import run, save
from elsync.study import robot
from elsync.study.paper import (
    BASELINE_CASES,
    BASELINES,
    CASES,
    EXTRA,
    SCHEMES,
    TWO_SIDED,
    comparison,
    precompile,
    summarize,
    summary_markdown,
    theorem4_overrides,
)
from elsync.study.records import FAILED, RETRY_FAILED, REUSED, record_metrics, record_run

FINDINGS_SAMPLES = 24  # gain pairs the study draws to set beside its verdicts (elsync findings for more)


def run_study(
    out: str | Path, seeds: int = 10, progress: Callable[[str], None] | None = None,
    overrides: dict | None = None, arms: tuple[str, ...] = robot.ARMS, schemes: tuple[str, ...] = (),
    retry_failed: bool = False, findings_samples: int = FINDINGS_SAMPLES, findings_dir: str | Path | None = None,
    command: str | None = None, status: Callable[[str], None] | None = None,
) -> dict:
    """Run every case for both schemes and write runs, figures, summary and report under
    ``out``; ``overrides`` (for example the gains of ``elsync tune``) apply to every ship
    scenario; ``arms``: the robot section's arms (``()``: none); ``schemes``: other registered
    schemes run on every ship case beside the paper's two (their gains from the scenarios or
    ``overrides``). Each headline verdict is set beside the share of the gain space that agrees
    with it: ``findings_dir`` an earlier ``elsync findings`` folder to read, or else
    ``findings_samples`` pairs drawn and run here (into ``out/findings``; 0: none). The six cases
    run again with paper/theorem4's gains (under ``out/theorem4``), their verdicts beside. Returns
    where everything went, how long it took and the verdicts (:func:`verdicts`); ``command``: the
    command line the report names; ``status(label)``: what is being done where no run advances
    (compiling, drawing, the findings)."""
    from concurrent.futures import as_completed

    out = Path(out)
    t0 = time.perf_counter()
    others = tuple(s for s in schemes if s not in SCHEMES)
    for case in CASES:  # a scheme without gains is refused before anything runs
        for scheme in others:
            load_scenario(case.scenario, overrides).gains(scheme)
    # (and a --findings folder that is not one: before the runs, not after them)
    earlier = None if findings_dir is None else (findings_dir, _earlier_findings(findings_dir))
    precompile(overrides=overrides, arms=arms, status=status, others=others)
    # netCDF files and figures are written by two helper processes while the runs go on: they
    # took more time than the runs themselves
    pool = helper_pool(2)
    REUSED.clear()
    FAILED.clear()
    RETRY_FAILED["on"] = retry_failed
    writes = []
    records, first, spread = [], {}, {}
    for case in CASES:
        sc = load_scenario(case.scenario, overrides)
        for scheme in dict.fromkeys(SCHEMES + (BASELINES if case.scenario in BASELINE_CASES else ()) + others):
            for seed in range(seeds if case.random else 1):
                ds, m = record_run(out, sc, scheme, seed, pool, writes)
                if m is None:  # failed: recorded, and the study goes on without it
                    continue
                records.append(m)
                if seed == 0:
                    first[(case.scenario, scheme)] = ds
                if case.random and scheme in SCHEMES:  # Figures 3–8 shade the spread over seeds
                    spread.setdefault((case.scenario, scheme), []).append(coordination_errors(ds))
                if progress:
                    progress(f"{case.scenario} {scheme} seed {seed}")
    two_sided = _two_sided(out, overrides, pool, writes)
    if progress:
        progress(f"{TWO_SIDED} seed 0")
    figures, robot_figures, begun = {}, {}, _Answer(None)

    def arms_figures(first: dict, done: set[str]) -> None:  # (after each arm's case: each figure once, its runs over)
        robot_figures.update(robot_report.write_figures(first, out / "figures", pool, arms, done, robot_figures))

    try:
        # the ships' figures drawn now, by the helpers, while this process runs the rest: the
        # figures were the longest phase, and the helpers idle during the runs
        figures |= write_figures(first, out / "figures", pool, spread)
        figures["baselines"] = pool.submit(baseline_figure, {k: ds for k, ds in first.items()
                                                             if k[0] == "paper/noise"},
                                           out / "figures" / "baselines.png")  # fmt: skip
        if two_sided[0] is not None:
            figures["two_sided"] = pool.submit(formation_figure, two_sided[0], out / "figures" / "two_sided.png",
                                               TWO_SIDED)  # fmt: skip
        for name, extra in EXTRA.items():
            sc = load_scenario(name, overrides)
            for scheme in extra:
                for seed in range(seeds):  # metrics only: these runs feed the table, not the figures
                    if (m := record_metrics(out, sc, scheme, seed)) is not None:
                        records.append(m)
                    if progress:
                        progress(f"{name} {scheme} seed {seed}")
        beside = _theorem4(out, seeds, progress, overrides)
        # the findings begun now, beside the arms' runs (which do not take both cores to their end)
        begun = _begin_findings(out, findings_samples, earlier, min(seeds, 2), progress, status)
        robot_records, _ = robot.run_robots(out, seeds, pool, writes, progress, arms, arms_figures)
        records += robot_records
        summary = summarize(records)
        with atomic(out / "summary.csv") as tmp:
            summary.to_csv(tmp, index=False)
        write_text(out / "summary.md", summary_markdown(summary))
    except BaseException:  # (the runs' files already queued are still written; figures not begun are not)
        for f in (*figures.values(), *robot_figures.values()):
            f.cancel()
        begun.cancel()
        raise
    with pool:
        # the findings' end while the helpers draw (they are on processes of their own, and this
        # one mostly waits: the figures after the runs were 12 s of it, the findings 20 s)
        try:
            pending = [*figures.values(), *robot_figures.values(), *writes]
            gain_space = begun.result()
        except BaseException:  # (as above: the files queued are written, figures not begun are not)
            for f in (*figures.values(), *robot_figures.values()):
                f.cancel()
            begun.cancel()
            raise
        for done, _ in enumerate(as_completed(pending), 1):  # (a failed one is told apart below)
            if status:
                status(f"drawing the figures and writing the runs' files: {done} of {len(pending)}")
        figures = {k: _result(f) for k, f in figures.items()}
        robot_figures = {k: p for k, f in robot_figures.items() if (p := _result(f)) is not None}
        for w in writes:
            w.result()
    robots = (robot_records, robot_figures) if arms else None
    failed = [(str(d.relative_to(out)), reason) for d, reason in FAILED]
    beside_summary = summarize(beside) if beside else None
    report = write_report(out / "report.html", summary, figures, seeds, overrides, robots, others, two_sided[1],
                          failed, gain_space, beside_summary, command)  # fmt: skip
    return {"runs": len(records) + len(beside) + (two_sided[0] is not None), "resumed": len(REUSED),
            "failed": failed, "out": str(out), "report": str(report), "seconds": time.perf_counter() - t0,
            "verdicts": verdicts(summary, beside_summary, gain_space)}  # fmt: skip


def _theorem4(out: Path, seeds: int, progress: Callable[[str], None] | None, overrides: dict | None) -> list[dict]:
    """The six cases again with the gains of paper/theorem4 (those that pass Theorems 1, 3 and
    4) over ``overrides``, metrics only, under ``out/theorem4``: their verdicts go beside the
    headline gains'."""
    t4, records = {**(overrides or {}), **theorem4_overrides()}, []
    for case in CASES:
        sc = load_scenario(case.scenario, t4)
        for scheme in SCHEMES:
            for seed in range(seeds if case.random else 1):
                if (m := record_metrics(out / "theorem4", sc, scheme, seed)) is not None:
                    records.append(m)
                if progress:
                    progress(f"{case.scenario} {scheme} seed {seed} (Theorem-4 gains)")
    return records


def verdicts(summary, beside, gain_space: dict | None) -> list[dict]:
    """Per disturbance case: the verdict with the headline gains, with the Theorem-4 gains, and
    the share of the gain space on which the rule holds (None where not known; the Theorem-4
    verdict "not run" where none of those runs finished)."""
    t4 = {c["case"].scenario: c["agrees"] for c in comparison(beside)} if beside is not None else None
    space = (gain_space or {}).get("findings", {})
    return [{"scenario": c["case"].scenario, "agrees": c["agrees"],
             "theorem4": t4.get(c["case"].scenario) if t4 is not None else "not run",
             "share": (f["fraction"] if (f := space.get(c["case"].scenario)) and f["pairs"] else None),
             "pairs": f["pairs"] if f else 0} for c in comparison(summary)]  # fmt: skip


def _earlier_findings(folder: str | Path) -> dict:
    """The answer of an earlier ``elsync findings`` run in ``folder`` (``--findings``)."""
    path = Path(folder) / "findings.json"
    answer = read_record(path)
    if answer is None or "findings" not in answer:
        raise InputError(f"--findings: {path} is not the findings.json of an `elsync findings` run")
    if answer.get("window") is not None:  # (its shares beside verdicts measured over another window)
        raise InputError(f"--findings: {folder} measured its runs over the steady window {answer['window']} "
                         "(elsync findings --window), the study over its scenarios' own; give a folder of "
                         "elsync findings without --window")  # fmt: skip
    from elsync.findings import scenarios_digest

    if answer.get("scenarios") != scenarios_digest():  # (its shares beside verdicts of other scenario files)
        raise InputError(f"--findings: {folder} was run on other paper/* scenario files (their gains or steady "
                         "window have changed since, or an elsync before they were recorded); run elsync findings "
                         "again into a new folder")  # fmt: skip
    answer.setdefault("figure", str(Path(folder) / "findings.png"))
    return answer


def _findings(out: Path, samples: int, earlier: tuple[str | Path, dict] | None, seeds: int,
              progress: Callable[[str], None] | None, status: Callable[[str], None] | None = None,
              ) -> dict | None:  # fmt: skip
    """The gain-space answer the report sets beside its verdicts: ``earlier``'s (a folder and
    its :func:`_earlier_findings`), or ``samples`` pairs drawn and run here (None: none asked for)."""
    return _begin_findings(out, samples, earlier, seeds, progress, status).result()


class _Answer:
    """An answer already there, as a future's ``result()`` and ``cancel()``."""

    def __init__(self, value) -> None:
        self.value = value

    def result(self):
        return self.value

    def cancel(self) -> None:
        pass


class _Findings:
    """:func:`_findings` going on on a thread of this process, on two processes forked from it
    now (with the closed loops loaded so far: the ships', all that the findings run); ``result()``
    waits for the answer (their status shown from then on: before, the rest of the study's is),
    ``cancel()`` stops it (its processes ended: what they ran is lost, the records on disk whole)."""

    def __init__(self, samples: int, seeds: int, own: Path, progress, status) -> None:
        from concurrent.futures import Future

        import scipy.optimize  # noqa: F401  (a match's brentq: imported once, here, not by each process)

        self.samples, self.progress, self.status = samples, progress, status
        self.told, self.shown, self.on_cluster = None, False, False
        self._ending, self._stop = threading.Lock(), threading.Event()  # (two shutdowns at once close its queues twice)
        # forked here, on this thread, at their first task (not from the thread below, while this one runs)
        self.pool = helper_pool(2)
        self.pool.submit(int).result()
        self.future: Future = Future()
        # a daemon: findings gone on to a Dask cluster (a helper died) cannot be stopped, and do not hold the exit
        threading.Thread(target=self._work, args=(seeds, own), name="findings", daemon=True).start()

    def _tell(self, stage: str, i: int, n: int) -> None:
        self.told = f"findings over {self.samples} gain pairs: {stage} {i} of {n}"
        if self.shown and self.status:
            self.status(self.told)

    def _work(self, seeds: int, own: Path) -> None:
        from concurrent.futures.process import BrokenProcessPool

        from elsync.findings import findings

        self.future.set_running_or_notify_cancel()
        try:
            try:
                answer = findings(self.samples, seeds, own, workers=2, progress=self._tell, pool=self.pool)
            except BrokenProcessPool:  # (one was killed: out of memory, a signal) the rest on a cluster, from disk
                if self._stop.is_set():
                    raise
                self.on_cluster = True
                if self.status:
                    self.status("findings: a helper process died; going on with a Dask cluster from what is on disk")
                answer = findings(self.samples, seeds, own, workers=2, progress=self._tell)
            finally:
                self._end()
        except BaseException as exc:  # (raised where the answer is asked for)
            self.future.set_exception(exc)
        else:
            self.future.set_result(answer)

    def _end(self) -> None:
        with self._ending:
            self.pool.shutdown(wait=True, cancel_futures=True)

    def result(self) -> dict:
        self.shown = True
        if self.told and self.status:
            self.status(self.told)
        answer = self.future.result()
        if self.progress:
            self.progress(f"findings: {self.samples} gain pairs")
        return answer

    def cancel(self) -> None:
        from concurrent.futures import wait

        self._stop.set()
        with self._ending:  # (its thread's waits on their tasks end: it ends, unless gone on to a cluster)
            stop_processes(self.pool)
        if not self.on_cluster:
            wait([self.future])


def _begin_findings(out: Path, samples: int, earlier: tuple[str | Path, dict] | None, seeds: int,
                    progress: Callable[[str], None] | None, status: Callable[[str], None] | None = None,
                    ) -> _Findings | _Answer:  # fmt: skip
    """:func:`_findings`'s answer to come: begun now where it is to be run (the rest of the
    study goes on meanwhile: a core was idle while the arms' runs ended, and at the findings' end)."""
    from elsync.sim.compile import package_digest

    if earlier is not None:
        if progress:
            progress(f"findings: read from {earlier[0]}")
        return _Answer(earlier[1])
    if samples <= 0:
        return _Answer(None)
    own = out / "findings"
    done = read_record(own / "findings.json")
    if done is not None and done.get("package") != package_digest():  # the study's own folder: redone
        shutil.rmtree(own)
    # on two processes of its own forked from this one, which have the study's loops loaded (a
    # Dask cluster's workers started, imported and loaded them again: 5 s of CPU)
    return _Findings(samples, seeds, own, progress, status)


def _result(future):
    """A figure's path, or None where it needs a run that failed."""
    try:
        return future.result()
    except KeyError:
        return None


def _two_sided(out: Path, overrides: dict | None, pool, writes: list) -> tuple:
    """The two-sided replenishment, each receiving ship its own scheme: its result and metrics."""
    sc = load_scenario(TWO_SIDED, overrides)
    folder = out / "runs" / "unrep-two-sided" / "own" / "seed-0"
    try:
        ds = run(sc, seed=0)
    except ElsyncError as exc:
        FAILED.append((folder, f"{type(exc).__name__}: {exc}"))
        return None, None
    folder.mkdir(parents=True, exist_ok=True)
    writes.append(pool.submit(save, ds, folder / "result.nc"))
    per = follower_metrics(ds, sc, 0)
    write_json(folder / "metrics.json", {"followers": per})
    return ds, per


def total_runs(seeds: int, arms: tuple[str, ...] = robot.ARMS, schemes: tuple[str, ...] = ()) -> int:
    others = tuple(s for s in schemes if s not in SCHEMES)
    per_case = (len(dict.fromkeys(SCHEMES + (BASELINES if c.scenario in BASELINE_CASES else ()) + others))
                for c in CASES)  # fmt: skip
    extra = sum(len(runs) for runs in EXTRA.values()) * seeds
    ships = sum(n * (seeds if c.random else 1) for n, c in zip(per_case, CASES, strict=True))
    theorem4 = len(SCHEMES) * sum(seeds if c.random else 1 for c in CASES)  # the cases again, Theorem-4 gains
    return ships + extra + theorem4 + 1 + robot.total_runs(seeds, arms)  # + the two-sided replenishment
