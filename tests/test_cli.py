import json
import os

import xarray as xr
from typer.testing import CliRunner

from elsync.cli import app
from elsync.sim.cf import per_dof

runner = CliRunner()


def test_run_writes_result_and_metrics(tmp_path):
    out = tmp_path / "run"
    res = runner.invoke(app, ["run", "paper/nominal", "--scheme", "dynamic", "--seed", "3",
                              "--out", str(out), "--set", "t_end=30"])  # fmt: skip
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["scheme"] == "dynamic" and m["seed"] == 3 and m["steady_window"] == [20.0, 30.0]
    assert set(m["gains"]) == {"L1", "L2", "lam", "Kp", "Kd"} and len(m["gains"]["Kp"]) == 3
    for key in ("coordination_error_bound", "coordination_error_rms", "coordination_velocity_error_bound",
                "estimation_position_bound", "estimation_velocity_bound", "tau_peak", "tau_rms"):
        assert len(m[key]) == 3, key
    ds = xr.open_dataset(out / "result.nc", engine="netcdf4")
    for var in ("leader_position", "leader_velocity", "follower_position", "follower_velocity",
                "leader_position_estimate", "leader_velocity_estimate", "tau", "e_hat", "s_hat"):
        assert per_dof(ds, var).dims == ("time", "dof"), var
    assert ds.attrs["scheme"] == "dynamic" and ds.attrs["seed"] == 3
    assert 't_end = 30.0' in ds.attrs["scenario"] and ds.attrs["elsync_version"]
    assert (out / "errors.png").stat().st_size > 10_000
    # the result shown before its figures are drawn, then the figures named once written
    def bare(text):  # (rich wraps and folds the lines: compared without white space)
        return "".join(text.split())

    told = bare(res.output).index(bare(f"wrote {out}/result.nc, metrics.json; drawing errors.png, trajectory.png, "
                                       "forces.png"))  # fmt: skip
    assert 0 < bare(res.output).index("settling_time=") < told
    assert bare(res.output).endswith(bare(f"forces.png wrote {out}/errors.png, trajectory.png, forces.png"))


def test_bad_input_is_one_line_error_not_traceback(tmp_path):
    res = runner.invoke(app, ["run", "paper/nominal", "--set", "schemes.kinematic.gains.L2=-2",
                              "--out", str(tmp_path)])  # fmt: skip
    assert res.exit_code == 2
    assert "schemes.kinematic.gains.L2 must be positive definite" in res.output
    assert "Traceback" not in res.output


def test_diverging_run_saves_partial_result(tmp_path):
    res = runner.invoke(app, ["run", "paper/nominal", "--scheme", "dynamic", "--out", str(tmp_path),
                              "--set", "schemes.dynamic.gains.L2=1e9", "--set", "t_end=20"])  # fmt: skip
    assert res.exit_code == 2, res.output
    assert "diverged at t =" in res.output
    assert (tmp_path / "result.partial.nc").exists()


def _no_room(kind, *args, **kwargs):  # (a module's function: the drawing processes are sent it by name)
    raise RuntimeError(f"no room to draw {kind}")


def _no_room_for_paths(draw, kind, *args, **kwargs):  # (only the paths figure, which a forked process draws)
    if kind == "trajectory":
        raise RuntimeError("no room to draw the paths")
    return draw(kind, *args, **kwargs)


def test_a_figure_that_fails_on_a_process_forked_by_the_drawing_one_ends_the_run_after_the_others(tmp_path,
                                                                                               monkeypatch):
    """A figure that raises on one of the processes the drawing process forks (the paths: the
    errors figure is the drawing process's own) ends the run with its one-line error, after the
    other figures and the data are written."""
    import functools

    import elsync.cli as cli

    monkeypatch.setattr(cli, "_draw", functools.partial(_no_room_for_paths, cli._draw))
    res = runner.invoke(app, ["run", "paper/nominal", "--set", "t_end=4", "--set", "steady_window=[2.0, 4.0]",
                              "--out", str(tmp_path)])  # fmt: skip
    assert res.exit_code == 2 and "no room to draw the paths" in res.output and "Traceback" not in res.output
    assert all((tmp_path / name).is_file() for name in ("result.nc", "metrics.json", "errors.png", "errors.svg",
                                                        "forces.png", "forces.svg"))  # fmt: skip
    assert not (tmp_path / "trajectory.png").exists()


def _no_fork_for_siblings(real, workers: int = 2, then=None):  # (the drawing process's own pool still forks)
    if then is None:
        raise OSError(11, "Resource temporarily unavailable")
    return real(workers, then)


def test_a_drawing_process_that_cannot_fork_draws_every_figure_itself(tmp_path, monkeypatch):
    """Where the drawing process cannot fork the others (a process limit, no memory), it draws
    every figure itself: the run ends as it would."""
    import functools

    import elsync._processes

    monkeypatch.setattr(elsync._processes, "helper_pool",
                        functools.partial(_no_fork_for_siblings, elsync._processes.helper_pool))  # fmt: skip
    res = runner.invoke(app, ["run", "paper/nominal", "--set", "t_end=4", "--set", "steady_window=[2.0, 4.0]",
                              "--out", str(tmp_path)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert all((tmp_path / f"{name}.{ext}").is_file() for name in ("errors", "forces", "trajectory")
               for ext in ("png", "svg"))  # fmt: skip


def test_a_run_of_several_followers_and_a_figure_that_fails(tmp_path, monkeypatch):
    """Several followers: a table each, then every figure named (drawn, then said written). A
    figure that raises (in a drawing process, forked after this patch) ends the run with the
    one-line error, after its tables, result.nc and metrics.json are out."""
    import elsync.cli as cli

    def bare(text):  # (rich wraps and folds the lines: compared without white space)
        return "".join(text.split())

    args = ["run", "paper/unrep-two-sided", "--set", "t_end=30", "--out"]
    res = runner.invoke(app, [*args, str(tmp_path / "two")])
    assert res.exit_code == 0, res.output
    figures = "errors_port.png, errors_starboard.png, formation.png, trajectory.png, forces.png"
    told = bare(res.output).index(bare(f"wrote {tmp_path}/two/result.nc, metrics.json; drawing {figures}"))
    assert bare(res.output)[:told].count("steadywindow") == 2  # (a table each)
    assert bare(res.output).endswith(bare(f"{figures} wrote {tmp_path}/two/{figures}"))
    assert all((tmp_path / "two" / f.strip()).is_file() for f in figures.split(","))

    monkeypatch.setattr(cli, "_draw", _no_room)
    res = runner.invoke(app, [*args, str(tmp_path / "bad")])
    assert res.exit_code == 2 and "no room to draw" in res.output and "Traceback" not in res.output
    assert bare(res.output).count("steadywindow") == 2
    assert (tmp_path / "bad" / "result.nc").is_file() and (tmp_path / "bad" / "metrics.json").is_file()


def test_scenarios_and_leader_commands(tmp_path):
    res = runner.invoke(app, ["scenarios"])
    assert res.exit_code == 0 and "paper/nominal" in res.output
    from elsync.scenario import packaged_scenarios

    words = " ".join(res.output.split())  # (wrapped in its column: the words, in order)
    longest = max(packaged_scenarios().values(), key=len)  # (whole: they were cut at 100 characters)
    assert len(longest) > 150 and " ".join(longest.split()) in words
    res = runner.invoke(app, ["leader", "--out", str(tmp_path), "--set", "t_end=10"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "leader" / "result.nc").exists() and (tmp_path / "leader" / "leader.png").exists()


def test_arm_run_and_arm_input_errors(tmp_path):
    out = tmp_path / "arm"
    res = runner.invoke(app, ["run", "robot/planar-nominal", "--scheme", "kinematic", "--out", str(out),
                              "--set", "t_end=4", "--set", "steady_window=[2.0, 4.0]"])  # fmt: skip
    assert res.exit_code == 0, res.output
    ds = xr.open_dataset(out / "result.nc", engine="netcdf4")
    assert list(ds.dof.values) == ["x", "z"] and list(ds.joint.values) == ["joint1", "joint2"]
    assert per_dof(ds, "tau").dims == ("time", "joint") and ds.follower_joints.dims == ("time", "joint")
    assert ds.follower_position.attrs["units"] == "m" and (out / "errors.png").exists()
    for setting, message in (
        ("follower.x0=[0.1, 0.2, 0.3]", "scenario field 'follower.x0': must have 2 entries"),
        ("noise.enabled=true", "noise.follower"),
        ("follower.plant.friction_static='published'", "'follower.plant.friction_static': 'published' exists for"),
        ("follower.plant.damping='linear'", "'follower.plant.damping': applies to ships"),
        ("leader.reference.kind='sine'", "leader.reference.kind"),
        ("follower.plant.model='cybership2'", "must both be ships or both arms"),
        ("follower.plant.friction_viscous=[1, 2, 3]", "'follower.plant.friction_viscous': must have 2 entries"),
    ):
        res = runner.invoke(app, ["run", "robot/planar-nominal", "--out", str(tmp_path / "bad"), "--set", setting])
        text = " ".join(res.output.split())
        assert res.exit_code == 2 and message in text and "Traceback" not in text, (setting, text)
    res = runner.invoke(app, ["run", "paper/nominal", "--out", str(tmp_path / "bad"),
                              "--set", "follower.plant.payload=1"])  # fmt: skip
    assert res.exit_code == 2 and "'follower.plant.payload': applies to arms" in " ".join(res.output.split())


def test_import_elsync_leaves_the_heavy_libraries_to_where_they_are_used():
    """`import elsync` (benchmarks/bench_versions.py: import_s) loads none of the libraries
    it builds on (numpy, CasADi, pydantic, xarray, scipy, pandas, matplotlib, Dask): each name
    of elsync is imported on its first use, and is then the module's own."""
    import subprocess
    import sys

    heavy = ("numpy", "casadi", "pydantic", "xarray", "scipy", "pandas", "matplotlib", "dask", "distributed")
    code = (f"import sys, elsync; print(' '.join(m for m in {heavy!r} if m in sys.modules)); "
            "f = elsync.load_scenario; print(f is elsync.load_scenario, 'pydantic' in sys.modules, "
            "sorted(set(elsync.__all__) - set(dir(elsync))))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.splitlines() == ["", "True True []"]


def test_elsync_sim_cf_alone_loads_none_of_the_loops_and_every_name_of_elsync_sim_is_its_module_s():
    """``elsync.sim.cf`` (all a figure needs) loads neither CasADi nor pydantic nor the plants;
    each name of ``elsync.sim`` is the object its module defines, ``elsync.sim.run`` and
    ``elsync.sim.resolve`` the functions also once their modules are imported (as when the
    package imported its names at once), the modules in ``sys.modules``; its other submodules
    are its attributes (``elsync.sim.loop``), imported on first use."""
    import subprocess
    import sys

    code = """
import importlib, sys, types
import elsync.sim.cf
print(sorted(m for m in ("casadi", "pydantic", "elsync.plants", "elsync.sim.loop") if m in sys.modules))
import elsync.sim.run, elsync.sim.resolve
import elsync.sim as sim
from elsync.sim import run, resolve
print(isinstance(sim.run, types.FunctionType), run is sim.run is sys.modules["elsync.sim.run"].run,
      resolve is sim.resolve is sys.modules["elsync.sim.resolve"].resolve)
print(all(getattr(sim, name) is getattr(importlib.import_module(f"elsync.sim.{sim._LAZY[name]}"), name)
          for name in sim.__all__), sorted(set(sim.__all__) - set(dir(sim))))
import elsync
print(elsync.sim.loop is sys.modules["elsync.sim.loop"], elsync.sim.lanes.__name__, hasattr(sim, "nosuch"))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.splitlines() == ["[]", "True True True", "True []", "True elsync.sim.lanes False"]


def test_elsync_run_s_figures_are_drawn_by_processes_forked_before_its_imports(tmp_path):
    """``elsync run``'s drawing process is forked by the program before the command line is
    parsed (nothing of the run imported yet: it imports matplotlib while the run is computed) and
    told not to import dask.array; its figures are drawn on it and on processes forked from it
    with the data (at most one a core besides), each figure once, none importing the loops'
    modules (CasADi: the forces' limits come with the job); the program's exit freezes what it
    holds (no last garbage collections)."""
    import subprocess
    import sys

    code = f"""
import gc, os, sys
import elsync.cli as cli
main = os.getpid()
imports = cli._import_figures
def _import_figures():
    print("forked with", sorted(m for m in ("xarray", "pydantic", "casadi", "numpy") if m in sys.modules), flush=True)
    imports()
cli._import_figures = _import_figures
draw = cli._draw
def _draw(*args, **kwargs):
    draw(*args, **kwargs)
    assert "dask.array" not in sys.modules, "a drawing process imported dask.array"
    assert "casadi" not in sys.modules, "a drawing process imported the loops' modules"
    assert os.getpid() != main
    print("drawn", args[0], os.getpid(), flush=True)
cli._draw = _draw
take = cli._Drawer.take
def _take():
    print("started by main", cli._Drawer.early is not None, flush=True)
    return take()
cli._Drawer.take = _take
sys.argv = ["elsync", "run", "paper/nominal", "--set", "t_end=4", "--set", "steady_window=[2.0, 4.0]",
            "--out", {str(tmp_path)!r}]
try:
    cli.main()
finally:
    print("frozen", gc.get_freeze_count() > 0)
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    lines = done.stdout.splitlines()
    assert [line for line in lines if line.startswith(("forked", "started"))] == ["forked with []",
                                                                                "started by main True"]
    drawn = sorted(line.split()[1:] for line in lines if line.startswith("drawn"))
    assert [kind for kind, _ in drawn] == ["errors", "forces", "trajectory"]
    assert 2 <= len({pid for _, pid in drawn}) <= 1 + (os.cpu_count() or 1)
    assert lines[-1] == "frozen True"
    assert all((tmp_path / f"{name}.{ext}").is_file() for name in ("errors", "forces", "trajectory")
               for ext in ("png", "svg"))  # fmt: skip
    # (the errors' steady window came with the job: the run's own, [2, 4] s)
    assert "<!-- over the steady window, 2–4 s -->" in (tmp_path / "errors.svg").read_text()


def test_a_refused_run_ends_at_once_without_waiting_for_its_drawing_process(tmp_path):
    """The drawing process started for ``elsync run`` is ended, not waited for, where the run
    never gives it data: bad input inside the run, a command line refused before it (its
    imports here made to take a minute: the program ends within the timeout)."""
    import subprocess
    import sys

    code = """
import sys, time
import elsync.cli as cli
cli._import_figures = lambda: time.sleep(60)
sys.argv = ["elsync", "run", *sys.argv[1:]]
cli.main()
"""
    for args, message in ((["paper/nominal", "--set", "t_end=-1", "--out", str(tmp_path)], "t_end"),
                          (["paper/nominal", "--seed", "many"], "--seed")):  # fmt: skip
        done = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=30)
        assert done.returncode == 2 and message in done.stdout + done.stderr, done.stdout + done.stderr


def test_version_and_every_help_in_words_with_an_example():
    """``--version``; every command's help has an example and value hints as words (N, FILE,
    KEY=VALUE), never a Python type; ``scenarios`` is sorted by family."""
    import re

    import typer

    from elsync import __version__

    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.output.strip() == f"elsync {__version__}"
    commands = typer.main.get_command(app).commands
    assert len(commands) >= 16
    for name in ["", *commands]:
        res = runner.invoke(app, [*([name] if name else []), "--help"], terminal_width=200)
        assert res.exit_code == 0, (name, res.output)
        assert "Example:" in res.output, name
        assert not re.search(r"<(int|float|str|bool|path|list\[)", res.output), (name, res.output)
    res = runner.invoke(app, ["run", "--help"], terminal_width=200)
    assert "KEY=VALUE" in res.output and "SCENARIO" in res.output and "FILE" in res.output
    listed = re.findall(r"^\s+((?:paper|robot)/[\w-]+)\s", runner.invoke(app, ["scenarios"], terminal_width=200).output,
                        re.M)  # fmt: skip
    assert listed == sorted(listed) and "paper/theorem4" in listed and "robot/puma-nominal" in listed


def test_progress_off_a_terminal_is_one_line_per_phase_and_none_with_quiet(capsys, tmp_path):
    from elsync import cli

    labels = ["building and compiling the closed loops (or loading them): 1 of 3",
              "building and compiling the closed loops (or loading them): 3 of 3",
              "paper/nominal kinematic seed 0", "paper/nominal kinematic seed 1", "paper/nominal dynamic seed 0",
              "drawing the figures and writing the runs' files: 1 of 2"]  # fmt: skip
    for kind in (cli._Lines, cli._Silent):
        with kind() as bar:
            task = bar.add_task("paper study", total=5)
            for label in labels:
                bar.update(task, advance=1, description=label)
        lines = capsys.readouterr().out.splitlines()
        if kind is cli._Silent:
            assert lines == []
        else:
            assert lines == ["paper study (5 steps)", "building and compiling the closed loops (or loading them)",
                             "paper/… runs", "drawing the figures and writing the runs' files"]  # fmt: skip
    (tmp_path / "a-file").write_text("")
    res = runner.invoke(app, ["--quiet", "run", "paper/nominal", "--out", str(tmp_path / "a-file" / "run")])
    assert res.exit_code == 2 and "error" in res.output  # quiet keeps the errors
