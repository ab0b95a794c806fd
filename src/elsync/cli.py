"""The ``elsync`` command line."""

from __future__ import annotations

import functools
import gc
import json
import math
import os
import shlex
import signal
import sys
import tempfile
from pathlib import Path
from typing import Annotated, NoReturn

import typer
from rich import box
from rich.console import Console, Group
from rich.markup import escape
from rich.table import Table
from rich.text import Text
from typer.core import TyperGroup

from elsync._files import read_record, write_json, write_text
from elsync.errors import ElsyncError, InputError, SimulationDiverged

console = Console()
# typer ships its own click: its usage errors (bad options) are click's to print
_ClickException = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")
_DEBUG = {"on": False}  # set by the app's --debug option (or ELSYNC_DEBUG) on every invocation


def _sentence(exc: BaseException) -> str:
    """One sentence for an error elsync did not raise itself."""
    if isinstance(exc, UnicodeDecodeError):
        return f"a file is not UTF-8 text ({exc.reason} at byte {exc.start})"
    if isinstance(exc, OSError) and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror or exc}"
    if isinstance(exc, MemoryError):
        return "not enough memory for this run (a shorter t_end or a longer dt needs less)"
    return f"{type(exc).__name__}: {exc}"


# what an option's value is, in words (typer would print the Python type: <int>, <list[str]>)
_WORDS = {"scenario": "SCENARIO", "scheme": "SCHEME", "schemes": "A,B,…", "set_": "KEY=VALUE", "grid": "KEY=V1,V2,…",
          "gains": "FILE", "out": "DIR", "run_dir": "DIR", "findings": "DIR", "scheduler": "tcp://HOST:PORT",
          "bracket": "LOW,HIGH", "weights": "NAME=W,…", "follower": "NAME", "parameter": "KEY",
          "objective": "optimum|protocol", "protocol": "paper|settling"}  # fmt: skip
_TYPES = {"int": "N", "float": "X", "Path": "PATH", "str": "TEXT"}


def _in_words(param) -> None:
    """An option's value hint as a word (``N``, ``FILE``, ``KEY=VALUE``), a flag's as none."""
    if param.param_type_name == "argument":  # its name in capitals says it (SCENARIO, RUN_DIR): no type beside
        param.metavar = param.metavar or param.name.upper()
        param.display_type_rich = lambda ctx: None
        return
    if param.metavar is not None:
        return
    if getattr(param, "is_flag", False):
        param.metavar = ""
        return
    kind = str(param.bare_type()).removeprefix("list[").removesuffix("]") if hasattr(param, "bare_type") else ""
    param.metavar = _WORDS.get(param.name) or _TYPES.get(kind)


class _Guarded(TyperGroup):
    """Every command's errors as one sentence and an exit code, never a traceback (``--debug``
    or ``ELSYNC_DEBUG=1`` shows it): 2 for bad input or a failed run, 130 for an interrupt.
    Every option's value hint in words."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        for command in [self, *self.commands.values()]:
            for param in command.params:
                _in_words(param)
            command.get_help_option = self._wordless_help(command.get_help_option)

    @staticmethod
    def _wordless_help(make):
        def get_help_option(ctx):
            option = make(ctx)
            if option is not None:
                option.metavar = ""
            return option

        return get_help_option

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except (typer.Exit, typer.Abort, _ClickException):
            raise
        except KeyboardInterrupt:
            console.print("[red]interrupted[/red]: what was complete is on disk, nothing half-written")
            raise typer.Exit(130) from None
        except ElsyncError as exc:
            if _DEBUG["on"]:
                raise
            console.print(f"[red]error:[/red] {escape(str(exc))}", soft_wrap=True)  # (paths copy whole)
            raise typer.Exit(2) from None
        except Exception as exc:
            if _DEBUG["on"]:
                raise
            console.print(f"[red]error:[/red] {escape(_sentence(exc))} (elsync --debug … shows where)", soft_wrap=True)
            raise typer.Exit(2) from None


app = typer.Typer(cls=_Guarded, add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False)


_QUIET = {"on": False}  # set by the app's --quiet option


class _Lines:
    """Progress where there is no terminal to redraw (a log, a pipe, CI): one line per phase,
    the phase being what a label says before its first colon (or the whole label), with a bar's
    count where it has one; the same calls as :class:`rich.progress.Progress`."""

    def __init__(self) -> None:
        self.phase: str | None = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        return None

    def add_task(self, description: str, total: float | None = None, **_) -> int:
        self._say(description, total)
        return 0

    def update(self, task: int, description: str | None = None, total: float | None = None, **_) -> None:
        if description is not None:
            self._say(description, total)

    def _say(self, label: str, total: float | None) -> None:
        first = label.split(" ", 1)[0]
        if ":" in label:
            phase = label.split(":", 1)[0]
        elif "/" in first:  # a run ("paper/nominal kinematic seed 0"): the runs of its family
            phase = f"{first.split('/')[0]}/… runs"
        else:
            phase = label
        if phase != self.phase:
            self.phase = phase
            console.print(f"{phase}{f' ({total:g} steps)' if total else ''}", soft_wrap=True)


class _Silent(_Lines):
    """``--quiet``: no progress at all (errors and the results still said)."""

    def _say(self, label: str, total: float | None) -> None:
        return None


def _progress():
    """The progress display: a live bar on a terminal, one line per phase elsewhere, none with
    ``--quiet``."""
    from rich.progress import Progress

    if _QUIET["on"]:
        return _Silent()
    if not console.is_terminal:
        return _Lines()
    return Progress(console=console, transient=True)


def _version(value: bool) -> None:
    if value:
        from elsync._version import __version__

        console.print(f"elsync {__version__}")
        raise typer.Exit()


@app.callback()
def _options(
    debug: Annotated[bool, typer.Option("--debug", help="show the traceback of an error")] = False,
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="print elsync's version and exit")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", help="no progress display (results and errors still said)")]
    = False,
) -> None:
    """Output coordination control of Euler–Lagrange systems: a follower synchronized to a leader
    it only measures, through the kinematic or the dynamic observer (Kyrkjebø).

    Example: elsync paper --out results    (the paper's study: report, figures, table)"""
    _DEBUG["on"] = debug or os.environ.get("ELSYNC_DEBUG", "") not in ("", "0")
    _QUIET["on"] = quiet


def _out_dir(out: Path, option: str = "--out", writes: tuple[str, ...] = ()) -> Path:
    """An output folder, created and probed for writing before any work is done; none of the
    files it ``writes`` may be a folder there (found after the run, it lost the run)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{option}: {out} is a file, not a folder")
    if taken := [name for name in writes if (out / name).is_dir()]:
        raise InputError(f"{option}: {out} holds a folder where this command writes a file ({', '.join(taken)}): "
                         "move it, or choose another --out")  # fmt: skip
    if out.is_symlink() and not out.exists():
        raise InputError(f"{option}: {out} is a link to {os.readlink(out)}, which does not exist")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise InputError(f"{option}: cannot write in {out} ({exc.strerror or exc})") from None
    return out

SCHEME_HELP = ("a registered scheme: kinematic, dynamic, a baseline (highgain, derivative, difference) or your own "
               "(an elsync.schemes entry point, or a module named in ELSYNC_PLUGINS)")


def _parse_sets(sets: list[str] | None) -> dict[str, str]:
    out = {}
    for item in sets or []:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise InputError(f"--set expects KEY=VALUE with a scenario field as KEY, got {item!r}")
        if key.strip() in out:
            raise InputError(f"--set {key.strip()} given twice")
        out[key.strip()] = value.strip()
    return out


def _gains_file(path: Path | None) -> dict:
    from elsync.analysis.tuning import gains_overrides

    return {} if path is None else gains_overrides(str(path))


RUN_FILES = ("result.nc", "metrics.json", "animation.gif", "animation.mp4",
             *(f"{name}.{ext}" for name in ("errors", "formation", "trajectory", "forces") for ext in ("png", "svg")))


def _clear(out: Path, names: tuple[str, ...]) -> None:
    """Remove an earlier run's files that the new one does not write again (no stale results):
    these names, and where ``metrics.json`` goes the per-follower figures its record names."""
    if "metrics.json" in names:
        earlier = read_record(out / "metrics.json")
        earlier = earlier.get("followers") if isinstance(earlier, dict) else None  # (a damaged record: nothing)
        names += tuple(f"errors_{f}.{ext}" for f in (earlier if isinstance(earlier, dict) else ())
                       for ext in ("png", "svg"))  # fmt: skip
    for name in names:
        (out / name).unlink(missing_ok=True)


def _fail(exc: ElsyncError, out: Path, clear: tuple[str, ...] = RUN_FILES) -> NoReturn:
    """Keep what a diverged run computed (``out/result.partial.nc``), then leave the error to
    the guard (:class:`_Guarded`) to report."""
    if isinstance(exc, SimulationDiverged) and exc.partial is not None:
        from elsync.sim.run import save

        _clear(out, clear)  # an earlier run's complete results would read as this one's
        path = save(exc.partial, out / "result.partial.nc")
        console.print(f"[yellow]the run up to t = {exc.time:.6g} s is saved in {path}[/yellow]")
    raise exc


@app.command()
def scenarios() -> None:
    """List the packaged scenarios, by family, each with its description.

    Example: elsync scenarios"""
    from elsync.scenario import packaged_scenarios

    table = Table("scenario", "what it is", box=box.SIMPLE_HEAD)
    family = None
    for name, desc in sorted(packaged_scenarios().items()):
        if name.split("/")[0] != family:
            family = name.split("/")[0]
            table.add_row(f"[bold]{family}/[/bold]", "[bold]" + {"paper": "the paper's Section 4: Cybership II ships",
                          "robot": "Section 3.1: robot manipulators"}.get(family, "") + "[/bold]")  # fmt: skip
        table.add_row(f"  {name}", desc)  # (whole: cut at 100 characters, a case's point was lost)
    console.print(table)


@app.command()
def leader(
    scenario: Annotated[str, typer.Argument(help="packaged name or TOML path")] = "paper/nominal",
    out: Annotated[Path, typer.Option(help="output folder")] = Path("results"),
    set_: Annotated[list[str] | None, typer.Option("--set", help="KEY=VALUE override")] = None,
) -> None:
    """Simulate the leader alone under its tracking controller (its path and tracking error).

    Example: elsync leader paper/nominal --out results/leader"""
    from elsync.report.figures import leader_figure
    from elsync.sim.cf import pose_error
    from elsync.sim.run import run_leader, save

    target = _out_dir(out / "leader")
    try:
        ds = run_leader(scenario, **_parse_sets(set_))
    except ElsyncError as exc:
        _fail(exc, target)
    nc = save(ds, target / "result.nc")
    fig = leader_figure(ds, target / "leader.png")
    err = abs(pose_error(ds, "leader_position", "leader_reference")).max("time")
    shown = ", ".join(f"{d} {v:.3g}" for d, v in zip(err.dof.values, err.values, strict=True))
    console.print(f"leader: {ds.sizes['time'] - 1} RK4 steps of {ds.attrs['dt']} s, max tracking error {shown}")
    console.print(f"wrote {nc} and {fig}")


_ERROR_COLUMNS = (("coordination_error_bound", "error bound"), ("coordination_error_rms", "error rms"),
                  ("coordination_velocity_error_bound", "velocity error"),
                  ("estimation_position_bound", "estimate error"),
                  ("estimation_velocity_bound", "velocity estimate error"))  # fmt: skip
_FORCE_COLUMNS = (("tau_peak", "τ peak"), ("tau_rms", "τ rms"), ("tau_command_peak", "τ commanded peak"))


def _metrics_table(m: dict, follower: str = "") -> Group:
    """The run's metrics: one row per DOF (errors over the steady window, with units), one per
    force component (an arm's joints), then the numbers of one per run, lengths and angles apart."""
    who = f" · {follower}" if follower else ""
    title = f"{m['scenario']}{who} · {m['scheme']} · seed {m['seed']} · steady window {m['steady_window']} s"
    parts = []
    for names, units, columns, label in ((m["dof"], m.get("dof_units"), _ERROR_COLUMNS, "dof"),
                                         (m.get("force_dof", m["dof"]), m.get("force_units"), _FORCE_COLUMNS, "τ")):
        table = Table(title=title if not parts else None, box=box.SIMPLE_HEAD)
        table.add_column(label, no_wrap=True)
        table.add_column("unit", no_wrap=True)
        for _, head in columns:
            table.add_column(head, justify="right")
        for i, name in enumerate(names):
            table.add_row(name, units[i] if units else "", *(f"{m[key][i]:.3g}" for key, _ in columns))
        parts.append(table)
    length = next((u for u in m.get("dof_units", []) if u == "m"), "")
    lines = []
    for key, unit in (("settling_time", "s"), ("coordination_error_region", length),
                      ("orientation_settling_time", "s"), ("orientation_error_region", "rad"),
                      ("saturated_fraction", "")):  # fmt: skip
        status = m.get(key.replace("_time", "_status"), "settled") if key.endswith("settling_time") else ""
        if key in m and m[key] == m[key]:
            lines.append(f"{key} = {m[key]:.4g}{' ' + unit if unit else ''}")
        elif status and status != "no such DOF":  # (NaN: not settled, and why)
            lines.append(f"{key}: not settled ({status})")
    parts.append(Text("\n".join(f"  {line}" for line in lines)))
    return Group(*parts)


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help="packaged name (paper/nominal) or TOML path")],
    scheme: Annotated[str | None, typer.Option(help=SCHEME_HELP + "; default kinematic, or for several "
                                               "followers each its own")] = None,
    seed: Annotated[int, typer.Option(help="noise seed")] = 0,
    out: Annotated[Path, typer.Option(help="output folder")] = Path("results/run"),
    set_: Annotated[list[str] | None, typer.Option("--set", help="KEY=VALUE override")] = None,
    gains: Annotated[Path | None, typer.Option(help="a gains TOML (as elsync tune writes)")] = None,
    degrees: Annotated[bool, typer.Option(help="angles in errors.png in degrees (the data stay in radians)")] = False,
) -> None:
    """One coordination run: writes OUT/result.nc, OUT/metrics.json, OUT/errors.png,
    OUT/trajectory.png (the paths, a ship's hulls at scale) and OUT/forces.png (the actuator
    limits shaded where the scenario has them); several followers: metrics by follower,
    errors_NAME.png each and formation.png besides.

    Example: elsync run paper/nominal --scheme dynamic --out results/nominal-dynamic"""
    _out_dir(out, writes=("result.partial.nc", *RUN_FILES))
    drawer = _Drawer.take()  # forked first: it imports matplotlib on the core the imports below leave idle
    try:
        from elsync._xarray import defer_dask
        from elsync.analysis.metrics import coordination_metrics, follower_metrics
        from elsync.scenario import load_scenario
        from elsync.sim.compile import while_compiling
        from elsync.sim.run import run as run_one
        from elsync.sim.run import save

        try:
            sc = load_scenario(scenario, {**_gains_file(gains), **_parse_sets(set_)})
            with while_compiling(defer_dask):  # (xarray, for the run's dataset, imported while gcc runs)
                ds = run_one(sc, scheme=scheme, seed=seed)
        except ElsyncError as exc:
            _fail(exc, out)
        _clear(out, ("result.partial.nc", *RUN_FILES))
        several = "follower" in ds.dims
        if several:
            per = follower_metrics(ds, sc, seed)
            for name, m in per.items():
                drawer.add("errors", out / f"errors_{name}.png", follower=name, window=sc.window,
                           title=f"{sc.name} · {name} · {m['scheme']}", degrees=degrees)  # fmt: skip
            drawer.add("formation", out / "formation.png", title=sc.name)
        else:
            drawer.add("errors", out / "errors.png", title=f"{sc.name} · {ds.attrs['scheme']} scheme", degrees=degrees,
                       window=sc.window)  # (given: read from the dataset, it imported the loops' modules)
        drawer.add("trajectory", out / "trajectory.png", title=sc.name)
        # (the limits given: read from the dataset, they imported the loops' modules after the data came)
        drawer.add("forces", out / "forces.png", title=sc.name,
                   limits=sc.saturation_limits if sc.saturation.enabled else ())  # fmt: skip
        drawer.draw(ds)  # (the data and metrics written meanwhile: a figure that fails loses neither)
        save(ds, out / "result.nc")
        if several:
            write_json(out / "metrics.json", {"followers": per})
        else:
            m = coordination_metrics(ds, sc, ds.attrs["scheme"], seed, sc.follower_views(scheme)[0].gains)
            write_json(out / "metrics.json", m)
        # the result shown while its figures are drawn (they were two thirds of a first run's time)
        for name, metrics in per.items() if several else [("", m)]:
            console.print(_metrics_table(metrics, name))
        figures = ", ".join(path.name for _, path, _ in drawer.jobs)
        console.print(f"wrote {out}/result.nc, metrics.json; drawing {figures}")
        drawer.wait()
    finally:
        drawer.close()
    console.print(f"wrote {out}/{figures}")


def _draw(kind: str, ds, path: Path, title: str = "", degrees: bool = False, limits=None, window=None) -> None:
    """One of a run's figures, written to ``path`` (PNG and SVG); ``limits``: the forces';
    ``window``: the errors' steady window."""
    from elsync.report import figures

    if kind == "errors":
        figures.run_figure(ds, path, title=title, degrees=degrees, window=window)
    elif kind == "formation":
        figures.formation_figure(ds, path, title=title)
    elif kind == "forces":
        figures.save_figure(figures.forces_figure(ds, limits=limits, title=title), path)
    else:
        figures.save_figure(figures.trajectory_figure(ds, title=title), path)


class _Ended(BaseException):
    """A drawing process ended (SIGTERM) during its imports."""


def _end(signum, frame) -> None:
    raise _Ended


def _import_figures() -> None:
    """A drawing process's imports, made while the run is computed (xarray told first not to
    import dask.array: the data come as a Dataset, and the figures read it). Ended meanwhile (a
    refused run's, or its parent gone), it unwinds them first: matplotlib writing its font cache
    on a first import leaves no lock file behind."""
    previous = signal.signal(signal.SIGTERM, _end)
    try:
        from elsync._xarray import defer_dask

        defer_dask()
        import elsync.report.figures  # noqa: F401
    except _Ended:
        os._exit(0)
    except Exception:  # (an initializer's error breaks the pool, unsaid: the first figure says it)
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)


# a figure's drawing time, measured (an errors figure 0.56 s, forces 0.42 s, the paths 0.23 s):
# the longest are begun first
_COST = {"errors": 5, "formation": 4, "forces": 4, "trajectory": 2}
_DATA = {}  # the run's dataset, in a drawing process: those forked from it inherit it


def _draw_jobs(jobs: list) -> None:
    """``jobs`` drawn from the dataset in ``_DATA`` (every one, then the first error raised)."""
    failed = None
    for kind, path, kwargs in jobs:
        kwargs = dict(kwargs)
        follower = kwargs.pop("follower", None)
        ds = _DATA["ds"] if follower is None else _DATA["ds"].sel(follower=follower)
        try:
            _draw(kind, ds, path, **kwargs)
        except Exception as exc:  # (the other figures are still drawn)
            failed = failed or exc
    if failed is not None:
        raise failed


def _draw_all(ds, jobs: list, fork: bool = True) -> None:
    """A run's figures: the longest on this process, with ``fork`` the others each on a process
    forked from it with the data (as many as there are cores: the figures of a run were as long
    as their longest share, and the main process waits for them), longest first."""
    _DATA["ds"] = ds
    first, *rest = sorted(jobs, key=lambda job: -_COST.get(job[0], 3))
    if not fork or not rest:
        return _draw_jobs([first, *rest])
    from elsync._processes import cores, helper_pool

    siblings = None
    try:  # forked at the first submit, after _DATA is set: nothing is sent them but the jobs
        siblings = helper_pool(min(len(rest), cores()))
        others = [siblings.submit(_draw_jobs, [job]) for job in rest]
    except (ValueError, OSError):  # (no fork: a process limit, no memory) all drawn here
        if siblings is not None:
            siblings.shutdown(wait=False, cancel_futures=True)
        return _draw_jobs([first, *rest])
    with siblings:
        try:
            _draw_jobs([first])
        finally:
            for other in others:  # (every figure drawn before an error of any is raised)
                other.exception()
        for other in others:
            other.result()


class _Drawer:
    """A run's figures: one forked process, started before this one imports what the run needs
    (by :func:`main`, before the command line is parsed), imports matplotlib meanwhile, then takes
    the data once and draws them on itself and on processes forked from it with them (a first
    run's figures and their imports were half of its time; the drawing processes, forked after
    the data came, spent it importing, and the data were sent to each). Where there is no fork
    (Windows) the figures are drawn here, after the data."""

    early: _Drawer | None = None  # the one :func:`main` started for ``elsync run``

    def __init__(self) -> None:
        self.pool, self.jobs, self.pending = None, [], None
        try:
            from elsync._processes import helper_pool

            self.pool = helper_pool(1, then=_import_figures)
            self.pool.submit(int)  # (a fork pool starts its processes at its first task)
        except (ValueError, OSError):
            self.pool = None

    @classmethod
    def take(cls) -> _Drawer:
        """The drawer :func:`main` started, or one started now."""
        drawer, cls.early = cls.early or cls(), None
        return drawer

    def add(self, kind: str, path: Path, **kwargs) -> None:
        """A figure to draw: ``kind`` one of errors (``follower=`` for one of several), formation,
        trajectory, forces; ``kwargs`` the title, degrees, the forces' ``limits`` (``()``: none),
        the errors' steady ``window``."""
        self.jobs.append((kind, path, kwargs))

    def draw(self, ds) -> None:
        """Every figure added, drawn from ``ds`` (in the forked processes: here at :meth:`wait` without)."""
        from concurrent.futures.process import BrokenProcessPool

        if self.pool is not None:
            try:
                self.pending = self.pool.submit(_draw_all, ds, self.jobs).result
                return
            except BrokenProcessPool:  # (it died: killed, out of memory) drawn here, after the data
                pass
        self.pending = functools.partial(_draw_all, ds, self.jobs, fork=False)

    def wait(self) -> None:
        """Every figure drawn (the first error raised here)."""
        if self.pending is not None:
            self.pending()

    def close(self) -> None:
        """The process ended: at once where it was given nothing to draw (bad input, a failed run:
        the error is not kept waiting for its imports)."""
        if self.pool is None:
            return
        if self.pending is None:
            from elsync._processes import stop_processes

            stop_processes(self.pool)
        self.pool.shutdown(wait=True, cancel_futures=True)


@app.command()
def paper(
    out: Annotated[Path, typer.Option(help="output folder")] = Path("results"),
    seeds: Annotated[int, typer.Option(min=1, help="seeds of the random scenarios")] = 10,
    gains: Annotated[Path | None, typer.Option(help="a gains TOML (as elsync tune writes)")] = None,
    schemes: Annotated[str, typer.Option(help="comma-separated registered schemes; those beside kinematic and "
                                         "dynamic run on every ship case too")] = "kinematic,dynamic",
    retry_failed: Annotated[bool, typer.Option("--retry-failed", help="run again the runs recorded as failed")] = False,
    findings: Annotated[Path | None, typer.Option(help="an `elsync findings` folder whose shares of the gain "
                                                  "space the report sets beside its verdicts")] = None,
    findings_samples: Annotated[int, typer.Option(min=0, help="without --findings: gain pairs drawn and run "
                                                  "here for those shares (0: none)")] = 24,
) -> None:
    """The paper's Section 4 study: six scenarios, both schemes, figures, table and report; each
    headline verdict beside the share of the gain space that agrees with it.

    Example: elsync paper --out results --seeds 10"""

    from elsync.job import run_study, total_runs
    from elsync.schemes import get

    _out_dir(out)
    chosen = tuple(s.strip() for s in schemes.split(",") if s.strip())
    if not chosen:
        raise InputError(f"--schemes expects registered scheme names, comma-separated, got {schemes!r}")
    for s in chosen:
        get(s)
    if findings is not None and not (findings / "findings.json").is_file():
        raise InputError(f"--findings: {findings} holds no findings.json (the folder an `elsync findings --out` wrote)")
    from elsync.sweeps import tune_malloc

    tune_malloc()  # (before the study forks its helpers, who inherit it: a run's dataset reused, not mapped afresh)
    with _progress() as bar:
        shares = findings is not None or findings_samples > 0  # (one step more: the gain space's shares)
        task = bar.add_task("paper study", total=total_runs(seeds, schemes=chosen) + shares)
        try:
            result = run_study(out, seeds=seeds, overrides=_gains_file(gains), schemes=chosen,
                               retry_failed=retry_failed, findings_samples=findings_samples, findings_dir=findings,
                               command=shlex.join(["elsync", *sys.argv[1:]]),
                               status=lambda label: bar.update(task, description=label),
                               progress=lambda label: bar.update(task, advance=1, description=label))  # fmt: skip
        except ElsyncError as exc:
            _fail(exc, out)
    if result["resumed"]:
        console.print(f"resumed: {result['resumed']} runs already done were read back, not run again")
    for folder, reason in result["failed"]:
        console.print(f"[yellow]failed:[/yellow] {folder}: {escape(reason)}", soft_wrap=True)
    if result["failed"]:
        console.print(f"{len(result['failed'])} runs failed, left out of the table and figures (recorded as "
                      "failed.json; --retry-failed runs them again)")
    said = {True: "agrees with the paper", False: "disagrees with the paper", None: "the rule does not apply",
            "not run": "not run"}  # fmt: skip
    for v in result["verdicts"]:
        share = f"; holds on {100 * v['share']:.0f} % of {v['pairs']} gain pairs" if v["share"] is not None else ""
        console.print(f"  {v['scenario']}: {said[v['agrees']]}{share} (with the Theorem-4 gains: "
                      f"{said[v['theorem4']]})")  # fmt: skip
    console.print(f"{result['runs']} runs in {result['seconds']:.1f} s → {out}/runs, {out}/figures/fig3–8.png "
                  "(ships), robot_planar.png, robot_puma.png, robot_saturation.png, robot_singular.png, "
                  "robot_orientation.png (arms), "
                  "baselines.png, two_sided.png, "
                  f"{out}/theorem4/runs, {out}/summary.csv, {out}/summary.md, {result['report']}")  # fmt: skip


@app.command()
def sweep(
    scenario: Annotated[str, typer.Argument(help="packaged name or TOML path")],
    out: Annotated[Path, typer.Option(help="output folder (runs/, summary.csv, sweep.png)")],
    scheme: Annotated[str, typer.Option(help=SCHEME_HELP)] = "kinematic",
    seeds: Annotated[int, typer.Option(min=1, help="noise seeds per grid point")] = 1,
    grid: Annotated[list[str] | None, typer.Option(help="KEY=V1,V2,... or KEY=[V1, V2] (a TOML array, for "
                                                          "vector values); repeatable")] = None,
    scheduler: Annotated[str | None, typer.Option(help="address of a running Dask scheduler")] = None,
    workers: Annotated[int, typer.Option(min=1, help="local worker processes")] = 2,
    retry_failed: Annotated[bool, typer.Option("--retry-failed", help="run again the runs recorded as failed")] = False,
    lanes: Annotated[int | None, typer.Option(metavar="N", help="runs stepped together in SIMD lanes on each worker, "
                                              "the same numbers bit for bit (default: the CPU's width, 4 with AVX2, 8 "
                                              "with AVX-512; 1: one run at a time)")] = None,
) -> None:
    """Monte Carlo over seeds and a grid over any scenario field, on Dask; resumable. A run that
    fails is recorded with its reason (runs/<id>/failed.json, failures.csv) and the sweep goes on.

    Example: elsync sweep paper/noise --seeds 20 --grid schemes.kinematic.gains.Kp=10,20,40 --out sw"""

    from elsync.batch import grid_points, parse_grid
    from elsync.scenario import load_scenario
    from elsync.sim.lanes import check_lanes
    from elsync.sweeps import sweep as run_sweep

    if lanes is not None:
        check_lanes(lanes, "--lanes")
    _out_dir(out)
    parsed = parse_grid(grid or [])
    for point in grid_points(parsed):  # refuse a bad grid before starting any worker
        load_scenario(scenario, point).gains(scheme)
    with _progress() as bar:
        task = bar.add_task(f"sweep {scenario} {scheme}", total=None)

        def advance(i: int, n: int) -> None:
            bar.update(task, description=f"sweep {scenario} {scheme}: runs", completed=i, total=n)

        def status(what: str) -> None:  # (a phase of its own off a terminal: no colon in it)
            bar.update(task, description=what)

        result = run_sweep(scenario, scheme, out, seeds=seeds, grid=parsed, scheduler=scheduler,
                           workers=workers, progress=advance, retry_failed=retry_failed, status=status,
                           lanes=lanes)  # fmt: skip
    if result["damaged"]:
        console.print(f"[yellow]{len(result['damaged'])} unreadable metrics.json run again:[/yellow] "
                      + ", ".join(result["damaged"]))
    console.print(f"{result['total']} runs: {result['ran']} ran, {result['skipped']} skipped (already done or failed "
                  f"before), {result['finished']} finished, {len(result['failures'])} failed → {out}/runs, "
                  f"{result['summary'] or 'no summary (no run finished)'}, "
                  f"{result['figure'] or 'no figure'}")  # fmt: skip
    for run_id, f in result["failures"].items():
        point = ", ".join(f"{k}={v}" for k, v in f["overrides"].items()) or "no grid"
        console.print(f"  failed: {run_id} (seed {f['seed']}, {escape(point)}): {escape(f['reason'])}")
    if result["failures"] and not retry_failed:
        console.print(f"  (a rerun skips them; --retry-failed runs them again; all in {out}/failures.csv)")


@app.command()
def findings(
    out: Annotated[Path, typer.Option(help="output folder (runs/, pairs/, pairs.csv, findings.json, findings.png)")],
    samples: Annotated[int, typer.Option(min=1, help="gain pairs to draw")] = 200,
    seeds: Annotated[int, typer.Option(min=1, help="seeds of the random cases (force, noise)")] = 5,
    protocol: Annotated[str, typer.Option(help="what the dynamic gains' common scale matches: paper (the nominal "
                                          "error region) or settling (the nominal settling time)")] = "paper",
    seed: Annotated[int, typer.Option(min=0, help="seed of the gain draws")] = 0,
    scheduler: Annotated[str | None, typer.Option(help="address of a running Dask scheduler")] = None,
    workers: Annotated[int, typer.Option(min=1, help="local worker processes")] = 2,
    retry_failed: Annotated[bool, typer.Option("--retry-failed", help="run again the runs recorded as failed")] = False,
    window: Annotated[str | None, typer.Option(metavar="LO,HI", help="the steady window every run is measured over, "
                                               "the match's included (default: the scenarios' own, paper/nominal's "
                                               "60-100 s)")] = None,
) -> None:
    """The paper's Section 4 findings across the gain space: gain pairs drawn by the paper's
    protocol (or --protocol settling), each finding judged on each pair by its written rule; the
    headline pair by its written rule in findings.json. Resumable, on Dask.

    Example: elsync findings --samples 200 --seeds 5 --out findings"""

    from elsync.findings import findings as run_findings  # (it refuses a protocol it has not, before any work)

    try:
        span = None if window is None else tuple(float(v) for v in window.split(","))
    except ValueError:
        span = ()
    if span is not None and len(span) != 2:
        raise InputError(f"--window expects LO,HI, two numbers in seconds, got {window!r}")

    with _progress() as bar:
        task = bar.add_task("findings", total=None)

        def advance(stage: str, i: int, n: int) -> None:
            bar.update(task, description=f"findings: {stage}", completed=i, total=n)

        def start() -> None:  # the output folder, once the scheduler answered
            _out_dir(out)

        answer = run_findings(samples, seeds, out, scheduler=scheduler, workers=workers, protocol=protocol,
                              seed=seed, retry_failed=retry_failed, progress=advance, start=start,
                              window=span)  # fmt: skip
    runs = answer["runs"] + answer["match_runs"]
    console.print(f"{answer['matched']} of {samples} pairs matched; {answer['match_runs']} runs to match and "
                  f"{answer['runs']} to judge and explain ({answer['ran']} run now), {answer['run_s']:.1f} s "
                  f"({runs / max(answer['run_s'], 1e-9):.0f} runs/s, drawing included), judged in "
                  f"{answer['judge_s']:.1f} s → {out}/pairs.csv, findings.json, {answer['figure']}")  # fmt: skip
    if (h := answer.get("headline")) is not None:
        console.print(f"headline pair: {h['pair_id']} (region {h['region']:.4g} m; nominal force peaks × "
                      f"{h['force_x_limits']['kinematic']:.3g} kinematic, × {h['force_x_limits']['dynamic']:.3g} "
                      "dynamic of the limits; its gains in findings.json → headline)")  # fmt: skip
    def share(f: dict) -> str:  # (a share of the pairs and its 95 % interval)
        lo, hi = f["interval95"]
        return f"{100 * f['fraction']:.0f} % [{100 * lo:.0f}–{100 * hi:.0f} %]" if f["pairs"] else "n/a"

    for scenario, f in answer["findings"].items():
        late = answer["window_sensitivity"]["shares"].get(scenario)
        late = "" if late is None else f"; judged on the steady window's second half: {100 * late:.0f} %"
        console.print(f"  {scenario}: holds on {share(f)} of {f['pairs']} pairs ({f['not_applicable']} not applicable"
                      f"{late})")  # fmt: skip
    if (spread := answer["window_sensitivity"]["nominal_late_dynamic_over_kinematic"]) is not None:
        console.print(f"matched over the whole window, the nominal regions over its second half: dynamic × "
                      f"{spread['median']:.3g} the kinematic one (median; 5–95 %: {spread['p05']:.3g}–"
                      f"{spread['p95']:.3g})")  # fmt: skip
    conv = answer["converged"]
    shares = ", ".join(f"{s.split('/')[1]} {share(f)} of {f['pairs']}" for s, f in conv["findings"].items()
                       if f["pairs"])  # fmt: skip
    console.print(f"the {conv['pairs']} of {conv['of']} judged pairs whose nominal errors have both converged by the "
                  f"window's start (second half's region ≥ {conv['threshold']:g} × the whole window's)"
                  + (f": {shares}" if shares else ""))  # fmt: skip
    if h is not None and math.isfinite(ratio := h["late_over_region"]["dynamic"]):
        console.print(f"the headline pair's dynamic nominal error: second half's region × {ratio:.3g} the whole "
                      f"window's ({'converged' if ratio >= conv['threshold'] else 'still converging'} as it opens)")


@app.command()
def replay(
    run_dir: Annotated[Path, typer.Argument(help="a sweep's runs/<run-id> folder")],
    out: Annotated[Path | None, typer.Option(help="where to write result.nc (default: run_dir)")] = None,
) -> None:
    """Re-run one sweep run from its record (scenario, scheme, seed, overrides).

    Example: elsync replay sw/runs/kinematic-0123abcd"""
    from elsync.sim.run import run as run_one
    from elsync.sim.run import save

    record = run_dir / "metrics.json"
    if not record.is_file() and (run_dir / "failed.json").is_file():
        record = run_dir / "failed.json"  # a run that failed: replayed, it fails again, its partial run kept
    if not record.is_file():
        raise InputError(f"{run_dir / 'metrics.json'} does not exist: RUN_DIR must be a sweep's runs/<run-id> folder")
    try:
        rec = json.loads(record.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{record} is not a run record ({exc})") from None
    missing = [k for k in ("run_id", "scenario_source", "scheme", "seed", "overrides") if not isinstance(rec, dict)
               or k not in rec]  # fmt: skip
    if not missing and not isinstance(rec["overrides"], dict):
        missing = ["overrides as a table"]
    if missing:
        raise InputError(f"{record} is not a sweep's run record (no {', '.join(missing)}): `elsync replay` re-runs "
                         "a sweep's runs/<run-id> folder")  # fmt: skip
    _out_dir(out or run_dir, writes=("result.nc", "result.partial.nc"))
    source = rec["scenario_source"]
    if (where := rec.get("scenario_file")) and Path(where).is_file():
        # the file the sweep ran (named relative to where it ran): not another of that name here
        source = where
    try:
        ds = run_one(source, scheme=rec["scheme"], seed=rec["seed"], **rec["overrides"])
    except ElsyncError as exc:
        _fail(exc, out or run_dir, clear=("result.nc",))  # (the sweep's record stays)
    path = save(ds, (out or run_dir) / "result.nc")
    console.print(f"replayed {rec['run_id']} → {path}")
    if record.name == "metrics.json" and (differ := _unlike_record(ds, rec)):
        where = f"its scenario file {source}" if Path(source).is_file() else f"the scenario {source}"
        console.print(f"[red]error:[/red] the replay does not reproduce the sweep's record ({differ}): {where}, or "
                      "elsync, has changed since the sweep ran; the replay is kept", soft_wrap=True)  # fmt: skip
        raise typer.Exit(1)


def _unlike_record(ds, rec: dict) -> str:
    """The first metric of a replayed run that is not its sweep record's, bit for bit, as
    "name: now, recorded"; "" where every one is."""
    import numpy as np

    from elsync.analysis.metrics import PER_DOF, SCALAR, metrics

    now = metrics(ds)
    for name in (*SCALAR, *PER_DOF):
        if name in rec and name in now:
            a, b = np.asarray(now[name], dtype=float), np.asarray(rec[name], dtype=float)
            if a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
                return f"{name}: {np.round(a, 6).tolist()} now, {np.round(b, 6).tolist()} recorded"
    return ""


@app.command()
def animate(
    run_dir: Annotated[Path, typer.Argument(help="a run's folder (its result.nc), as elsync run writes it")],
    out: Annotated[Path | None, typer.Option(metavar="FILE", help="FILE.gif, or FILE.mp4 where ffmpeg is installed "
                                             "(default: RUN_DIR/animation.gif)")] = None,
    frames: Annotated[int, typer.Option(min=2, help="instants shown, spread evenly over the run")] = 120,
    fps: Annotated[float, typer.Option(min=0.1, max=100.0, help="frames per second (a GIF's frames last whole "
                                             "hundredths of a second: at most 100)")] = 12.0,
) -> None:
    """A run as an animation: the ships moving on the chart with their hulls at scale and their
    wakes, or the arms moving over the leader's tool path.

    Example: elsync run paper/nominal --out results/nominal && elsync animate results/nominal"""
    import xarray as xr

    from elsync.report.animate import write_animation

    source = run_dir / "result.nc"
    if not source.is_file():
        raise InputError(f"{source} does not exist: RUN_DIR must be a folder elsync run wrote (its result.nc)")
    try:
        ds = xr.load_dataset(source, engine="netcdf4")
    except (OSError, ValueError) as exc:
        raise InputError(f"{source} is not a run's result.nc ({exc})") from None
    target = out or run_dir / "animation.gif"
    _out_dir(target.parent, "--out")  # (a file where its folder goes: said before the frames are drawn)
    if target.is_dir():
        raise InputError(f"--out: {target} is a folder; give the file to write (FILE.gif or FILE.mp4)")
    with console.status(f"drawing up to {frames} frames → {target}"):
        path = write_animation(ds, target, frames, fps)
    shown = min(frames, ds.sizes.get("time", 0))
    console.print(f"wrote {path} ({shown} frames at {fps:g} fps, {path.stat().st_size / 1e6:.1f} MB)")


@app.command()
def bench(
    scenario: Annotated[str, typer.Argument(help="scenario to time")] = "paper/nominal",
    json_out: Annotated[bool, typer.Option("--json", help="print one JSON object")] = False,
    repeats: Annotated[int, typer.Option(min=1, help="repeats of the elsync runs")] = 7,
) -> None:
    """Time elsync's compiled run against a numpy loop, python-control and CasADi's VM.

    Example: elsync bench paper/nominal --repeats 5"""
    from elsync.bench import bench as run_bench
    from elsync.bench import format_bench

    result = run_bench(scenario, repeats=repeats)
    print(json.dumps(result, indent=2) if json_out else format_bench(result))


@app.command()
def codegen(
    scenario: Annotated[str, typer.Argument(help="packaged name or TOML path")],
    out: Annotated[Path, typer.Option(help="output folder")],
    scheme: Annotated[str | None, typer.Option(help=SCHEME_HELP)] = None,
    follower: Annotated[str | None, typer.Option(help="a follower, by name (default: the first)")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="KEY=VALUE override")] = None,
) -> None:
    """Dependency-free C of the follower's sampled-data controller (step, API header, example, Makefile).

    Example: elsync codegen paper/nominal-sampled --scheme dynamic --out results/c"""
    from elsync.deploy import Follower
    from elsync.deploy import codegen as write_c

    _out_dir(out)
    files = write_c(Follower(scenario, scheme, follower=follower, **_parse_sets(set_)), out)
    console.print(f"wrote {', '.join(f.name for f in files)} in {out}; build with `make -C {out}`")


@app.command("serve-follower")
def serve_follower(
    scenario: Annotated[str, typer.Argument(help="packaged name or TOML path")],
    port: Annotated[int, typer.Option(help="UDP port to listen on (127.0.0.1)")],
    scheme: Annotated[str | None, typer.Option(help=SCHEME_HELP)] = None,
    rate: Annotated[float, typer.Option(help="sample rate [Hz]")] = 100.0,
    idle_timeout: Annotated[float, typer.Option(help="stop after this many seconds without a packet")] = 3.0,
) -> None:
    """The follower's controller as a UDP server: measurement packets in, τ packets out.

    Example: elsync serve-follower paper/nominal --scheme dynamic --port 9870"""
    from elsync.udp import serve_follower as serve

    result = serve(scenario, scheme, port, rate, idle_timeout)
    drops = ", ".join(f"{n} {why}" for why, n in result["dropped"].items() if n) or "none"
    console.print(f"follower: answered {result['answered']} packets, {result['measurement_gaps']} gaps held, "
                  f"{result['resynchronized']} resynchronized; dropped: {drops}")  # fmt: skip
    if result["time_mismatch"]:
        console.print(f"[red]warning:[/red] {result['time_mismatch']} packets' t did not advance by 1/--rate "
                      f"({1 / rate:g} s) a sample, which the follower stepped at: is the plant running at another "
                      "--rate?", soft_wrap=True)  # fmt: skip


@app.command("serve-plant")
def serve_plant(
    scenario: Annotated[str, typer.Argument(help="packaged name or TOML path")],
    follower: Annotated[str, typer.Option(metavar="HOST:PORT", help="HOST:PORT of a running serve-follower")],
    scheme: Annotated[str, typer.Option(help="scheme (for the scenario's initial state and gains)")] = "kinematic",
    seconds: Annotated[float, typer.Option(help="how long to run, in real time")] = 10.0,
    rate: Annotated[float, typer.Option(help="sample rate [Hz]")] = 100.0,
) -> None:
    """Simulate the ships in real time and exchange packets with a serve-follower.

    Example: elsync serve-plant paper/nominal --follower 127.0.0.1:9870 --seconds 10"""
    from elsync.udp import run_plant

    host, _, port = follower.rpartition(":")
    if not port.isdigit():
        raise typer.BadParameter(f"--follower expects HOST:PORT, got {follower!r}")
    stats = run_plant(scenario, scheme, (host or "127.0.0.1", int(port)), seconds, rate)
    _print_loop(stats)
    if stats.samples and not stats.on_time and not stats.late:  # (every packet lost: exit 0 said nothing)
        console.print(f"[red]error:[/red] no reply from {follower}: is elsync serve-follower running there (its "
                      "--idle-timeout counts from its start)?", soft_wrap=True)  # fmt: skip
        raise typer.Exit(1)


@app.command("udp-loop")
def udp_loop(
    scenario: Annotated[str, typer.Argument(help="packaged name or TOML path")] = "paper/nominal",
    scheme: Annotated[str, typer.Option(help=SCHEME_HELP)] = "kinematic",
    seconds: Annotated[float, typer.Option(help="how long to run, in real time")] = 10.0,
    rate: Annotated[float, typer.Option(help="sample rate [Hz]")] = 100.0,
) -> None:
    """Start serve-follower as a process and run the plant against it over UDP on loopback.

    Example: elsync udp-loop paper/nominal --scheme dynamic --seconds 10 --rate 100"""
    from elsync.udp import udp_loop as run_loop

    _print_loop(run_loop(scenario, scheme, seconds, rate))


def _print_loop(stats) -> None:
    console.print(f"{stats.samples} samples in {stats.wall_s:.2f} s ({stats.rate_hz:.1f} Hz): {stats.on_time} on time, "
                  f"{stats.late} late, {stats.lost} lost, {stats.overruns} overruns, max jitter "
                  f"{stats.max_jitter_ms:.2f} ms; x-y error {stats.error_start:.3f} m → {stats.error_end:.4f} m "
                  f"(max over the last half {stats.error_region_last_half:.4f} m)")  # fmt: skip


@app.command("check")
def check_gains(
    scenario: Annotated[str, typer.Argument(help="packaged name or TOML path")],
    scheme: Annotated[str, typer.Option(help=SCHEME_HELP)] = "kinematic",
    set_: Annotated[list[str] | None, typer.Option("--set", help="KEY=VALUE override")] = None,
    samples: Annotated[int, typer.Option(min=2, max=100_000, help="states of the envelope to sample")] = 200,
    gains: Annotated[Path | None, typer.Option(help="a gains TOML (as elsync tune writes)")] = None,
) -> None:
    """The paper's sufficient gain conditions over the operating envelope; exit 1 if any fails.

    Example: elsync check paper/theorem4 --scheme dynamic"""
    from elsync.analysis.conditions import check_with_bound
    from elsync.scenario import load_scenario

    sc = load_scenario(scenario, {**_gains_file(gains), **_parse_sets(set_)})
    conditions, bound = check_with_bound(sc, scheme, samples)  # (first: it refuses a scenario of several followers)
    unfit = _plants_unfit(sc, samples)
    if conditions is None:
        console.print(f"scheme {scheme!r} declares no conditions for its gains (elsync.schemes.Scheme.conditions): "
                      "nothing to check" + ("; the plants fail P1–P3 above" if unfit else ""))  # fmt: skip
        if unfit:
            raise typer.Exit(1)
        return
    if sc.is_arm and sc.leader.plant.orientation == "quaternion":
        console.print("orientation as unit quaternions: the theorems are proved for errors in a vector space; on SO(3) "
                      "these conditions are local ones (docs: theory, 'Orientation on SO(3)')")  # fmt: skip
    table = Table("condition", "", "margin (min eig)", "worst at", "change", title=f"{sc.name} · {scheme} scheme")
    for c in conditions:
        table.add_row(escape(c.name), "[green]holds[/green]" if c.holds else "[red]FAILS[/red]", f"{c.margin:.4g}",
                      c.worst, "" if c.holds else c.gains)  # fmt: skip
    console.print(table)
    if bound is not None:
        console.print(f"ultimate bound (Theorem 3, ‖η‖ ≤ √(λmax P/λmin P)·b/λmin Q, b = √((M_M L1_M)² + 5/4)·V_M): "
                      f"{bound.bound:.4g}  beside the simulated max ‖e‖ over the steady window: {bound.simulated:.4g} "
                      f"(λmin Q = {bound.q:.3g}, √(λmax P/λmin P) = {bound.p_ratio:.3g}, "
                      f"V_M = {bound.V_M:.3g})")  # fmt: skip
    elif scheme == "dynamic":
        console.print("ultimate bound: the dynamic scheme's (49) is garbled in the paper's text; not derived")
    failed = [c for c in conditions if not c.holds]
    if failed:
        console.print("[red]fails:[/red] " + escape("; ".join(f"{c.name} (change {c.gains})" for c in failed)))
        raise typer.Exit(1)
    if unfit:
        console.print("every condition holds, but the theorems assume P1–P3 of the plants, which fail above",
                      soft_wrap=True)  # fmt: skip
        raise typer.Exit(1)
    console.print("every condition holds")


def _plants_unfit(sc, samples: int) -> bool:
    """The properties the theorems assume (P1–P3, Assumption 1) checked on ``samples`` states of
    each plant of the user's own the follower is or is controlled with (the packaged ones'
    are the tests'); said for each, True where one fails (a control model with C = 0 passed
    every gain condition without a word)."""
    from elsync.plants import check_properties, make_plant

    (view,) = sc.follower_views()  # (one: check_with_bound refused several)
    entry = f"followers.{view.index}." if sc.followers else ""
    own = entry + "control_model" if sc.followers and sc.followers[0].control_model else "control_model"
    plants = {f"{entry or 'follower.'}plant": view.table.plant, own: view.control}
    unfit = False
    for label, cfg in plants.items():
        if not cfg.custom or (label.endswith("control_model") and cfg == view.table.plant):
            continue
        report = check_properties(make_plant(cfg), samples=samples)
        bad = [r for r in report.results if r.applies and not r.holds]
        said = ", ".join(f"{r.name} ({r.criterion} {r.value:.3g})" for r in bad)
        verdict = f"[red]FAIL[/red]: {escape(said)}" if bad else "P1–P3 and Assumption 1 hold"
        console.print(f"{label} {cfg.model}: the theorems' assumptions on {samples} states: {verdict}", soft_wrap=True)
        unfit = unfit or bool(bad)
    return unfit


def _short(v: float | list[float]) -> str:
    return "[" + ", ".join(f"{x:.4g}" for x in v) + "]" if isinstance(v, list) else f"{v:.4g}"


_TUNE_WEIGHTS = "region=1,estimation=0.5,effort=0.5"


@app.command()
def tune(
    scenario: Annotated[str, typer.Argument(help="packaged name or TOML path")],
    scheme: Annotated[str, typer.Option(help=SCHEME_HELP)] = "kinematic",
    objective: Annotated[str, typer.Option(help="optimum (weighted, under the actuator limits) or protocol (the "
                                                "kinematic scheme's nominal region at the least force)")] = "optimum",
    weights: Annotated[str, typer.Option(help="region=W,estimation=W,effort=W (protocol: effort only)")] = (
        _TUNE_WEIGHTS),
    generations: Annotated[int, typer.Option(min=1, help="CMA-ES generations")] = 15,
    diagonal: Annotated[bool, typer.Option("--diagonal", help="one gain per DOF instead of a scalar times I")] = False,
    seed: Annotated[int, typer.Option(min=0, max=2**32 - 1, help="CMA-ES seed")] = 0,
    set_: Annotated[list[str] | None, typer.Option("--set", help="KEY=VALUE override (the start, e.g.)")] = None,
    out: Annotated[Path, typer.Option(metavar="FILE", help="the gains TOML to write")] = Path("results/gains.toml"),
    no_check: Annotated[bool, typer.Option("--no-check", help="do not require the elsync check conditions")] = False,
) -> None:  # fmt: skip
    """Tune the gains by CMA-ES under the gain conditions of `elsync check`: a weighted
    objective under the actuator limits, or the paper's protocol. Writes a gains TOML for
    `--gains`.

    Example: elsync tune paper/nominal --scheme kinematic --generations 20 --out results/gains.toml"""

    from elsync.analysis.tuning import TuneInterrupted, Weights, gains_toml
    from elsync.analysis.tuning import tune as run_tune
    from elsync.scenario import load_scenario

    try:
        pairs = [item.split("=") for item in weights.split(",")]
        values = {k.strip(): float(v) for k, v in pairs}
        if len(values) != len(pairs) or not all(math.isfinite(v) and v >= 0 for v in values.values()):
            raise ValueError
        w = Weights(**values)
    except (TypeError, ValueError):
        raise InputError(f"--weights expects region=W,estimation=W,effort=W, each once, each a finite number ≥ 0, "
                         f"got {weights!r}") from None
    if objective not in ("optimum", "protocol"):
        raise typer.BadParameter(f"--objective must be optimum or protocol, got {objective!r}")
    if objective == "optimum" and not any((w.region, w.estimation, w.effort)):  # (J = 0: the start returned)
        raise InputError(f"--weights: at least one weight must be above 0, got {weights!r}")
    # (the protocol's region and angles are targets, not terms: their weights changed nothing)
    if objective == "protocol" and weights != _TUNE_WEIGHTS and (given := sorted(k for k in values if k != "effort")):
        raise InputError(f"--weights {','.join(given)}: --objective protocol weighs the effort only (the region "
                         "is its target); give --weights effort=W")  # fmt: skip
    if out.exists() and out.is_dir():
        raise InputError(f"--out: {out} is a folder; name the gains file to write")
    _out_dir(out.parent)
    with _progress() as bar:
        task = bar.add_task("CMA-ES", total=generations)

        def advance(g: int, j: float) -> None:
            bar.update(task, completed=g, description=f"CMA-ES best J = {j:.4f}")

        sc = load_scenario(scenario, _parse_sets(set_))  # the search starts from its gains
        try:
            r = run_tune(sc, scheme, w, generations, seed=seed, check_conditions=not no_check,
                         progress=advance, goal=objective, diagonal=diagonal)  # fmt: skip
        except TuneInterrupted as stop:
            kept = out.with_name(f"{out.stem}-interrupted.toml")
            out.parent.mkdir(parents=True, exist_ok=True)
            write_text(kept, gains_toml(scheme, stop.result["after"]["gains"]))
            best = stop.result["after"]
            caveat = ("; they fail the conditions: " + "; ".join(best["fails"]) if "fails" in best
                      else "; they diverged" if best.get("diverged") else "")  # fmt: skip
            console.print(f"[red]interrupted[/red] after {stop.generations} of {generations} generations: the best "
                          f"gains so far (J = {best['objective']:.4f}) are in {kept}{caveat}",
                          soft_wrap=True)  # (the path copies whole)
            raise typer.Exit(130) from None
    table = Table("", "objective", "region [m]", "v̂ bound [m/s]", "τ rms [N]", "conditions", "gains")
    for label in ("before", "after"):
        x = r[label]
        fails = "; ".join(x.get("fails", [])) or ("diverged" if x.get("diverged") else "hold")
        table.add_row(label, f"{x['objective']:.4f}", f"{x.get('region', float('nan')):.4g}",
                      f"{x.get('estimation', float('nan')):.4g}", f"{x.get('effort', float('nan')):.4g}", fails,
                      ", ".join(f"{k}={_short(v)}" for k, v in x["gains"].items()))  # fmt: skip
    console.print(table)
    out.parent.mkdir(parents=True, exist_ok=True)
    if "fails" in r["after"] or r["after"].get("diverged"):
        closest = out.with_name(f"{out.stem}-infeasible.toml")  # the search is not lost
        write_text(closest, gains_toml(scheme, r["after"]["gains"]))
        console.print(f"[red]no candidate passed the conditions in {generations} generations[/red] "
                      f"(more --generations, another --seed, or --no-check); the closest is in {closest}")  # fmt: skip
        raise typer.Exit(1)
    write_text(out, gains_toml(scheme, r["after"]["gains"]))
    console.print(f"wrote {out}; use it with `elsync run --gains {out}` or `elsync paper --gains {out}`")


@app.command()
def protocol(
    scenario: Annotated[str, typer.Argument(help="the nominal scenario")] = "robot/puma-nominal",
    parameter: Annotated[str, typer.Option(help="the dynamic gain to tune (scalar × I)")] = "schemes.dynamic.gains.Kp",
    bracket: Annotated[str, typer.Option(help="LOW,HIGH: where to look for the gain")] = "100,1000",
) -> None:
    """The one-gain protocol: one dynamic gain by Brent's method so that both schemes' nominal
    error regions have the same size (the Puma's shipped dynamic gains; the others come from
    `elsync tune --objective protocol`, which also keeps Theorem 4's conditions).

    Example: elsync protocol robot/puma-nominal --bracket 100,1000"""
    from elsync.study import match_regions

    try:
        lo, hi = (float(v) for v in bracket.split(","))
    except ValueError:
        raise typer.BadParameter(f"--bracket must be LOW,HIGH, got {bracket!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise InputError(f"--bracket must be LOW,HIGH with 0 < LOW < HIGH, got {bracket!r}")
    try:
        r = match_regions(parameter, (lo, hi), scenario=scenario)
    except ValueError as exc:
        if isinstance(exc, ElsyncError):
            raise
        raise InputError(f"--bracket {bracket}: the two schemes' regions do not cross between {lo:g} and {hi:g} "
                         f"({exc}); widen or move it") from None
    console.print(f"kinematic nominal region {r['kinematic_region']:.5f} m; {r['parameter']} = {r['value']:.4f} "
                  f"gives a dynamic region of {r['dynamic_region']:.5f} m")  # fmt: skip


def __getattr__(name: str):
    """``click_app``: the program as a click command (the docs site's CLI reference reads it)."""
    if name == "click_app":
        return typer.main.get_command(app)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def main() -> None:
    """The ``elsync`` program: a command, then the interpreter's exit without its last garbage
    collections (every object it still holds frozen: the exit of a study's process took 0.65 s,
    of a run's 0.23 s, to free what the end of the process frees anyway). Every file a command
    writes is closed by then."""
    command = next((arg for arg in sys.argv[1:] if not arg.startswith("-")), None)  # (no global option takes a value)
    try:
        if command == "run" and "--help" not in sys.argv:
            _Drawer.early = _Drawer()  # (typer's parsing of the command line was 0.4 s of a run's start)
        app()
    finally:
        if _Drawer.early is not None:  # (the command line refused before the run began)
            _Drawer.early.close()
        gc.freeze()


if __name__ == "__main__":  # pragma: no cover
    main()
