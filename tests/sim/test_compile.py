import warnings

import numpy as np
import pytest

import elsync
from elsync.sim import compile as jit
from elsync.sim import loop as loop_module
from elsync.sim.cf import per_dof


@pytest.fixture
def no_compiler(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("ELSYNC_CACHE_DIR", str(tmp_path / "cache"))
    saved = dict(jit._memory), dict(loop_module._compiled), set(jit._warned)
    jit._memory.clear()
    loop_module._compiled.clear()
    loop_module._cache.clear()
    jit._warned.clear()
    yield
    jit._memory.update(saved[0])
    loop_module._compiled.clear()
    loop_module._compiled.update(saved[1])
    jit._warned.clear()
    jit._warned.update(saved[2])
    loop_module._cache.clear()


def test_without_a_compiler_runs_in_the_vm_after_one_warning(no_compiler):
    with pytest.warns(RuntimeWarning, match="virtual machine") as record:
        vm = elsync.run("paper/nominal", scheme="dynamic", t_end=5.0)
    assert len([w for w in record if "virtual machine" in str(w.message)]) == 1
    assert vm.attrs["compiled"] == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no second warning
        elsync.run("paper/nominal", scheme="kinematic", t_end=5.0)


def test_vm_and_native_code_agree():
    native = elsync.run("paper/nominal", scheme="dynamic", t_end=5.0)
    assert native.attrs["compiled"] == 1
    import os

    os.environ["ELSYNC_JIT"] = "0"
    try:
        vm = elsync.run("paper/nominal", scheme="dynamic", t_end=5.0)
    finally:
        del os.environ["ELSYNC_JIT"]
    assert vm.attrs["compiled"] == 0
    np.testing.assert_allclose(per_dof(vm, "tau").values, per_dof(native, "tau").values, rtol=0, atol=1e-10)


@pytest.mark.parametrize(("overrides", "t_end", "before", "signal"), [
    ({"follower.v0": [300.0, 0.0, 0.0]}, 20.0, 1.0, "tau"),  # cubic surge damping: non-finite within steps
    ({"leader.controller.Kp": 1e6}, 5.0, 5.0, "leader_position"),  # beyond the leader's RK4 stability
])  # fmt: skip
def test_native_horizon_and_vm_chunks_stop_a_diverging_run_alike(overrides, t_end, before, signal):
    """The native horizon loops (the leader's pass, then the rest) stop after the first
    non-finite state, the VM's joint step at the end of its chunk: whether the follower or the
    leader diverges, both report the same time and signal, with the same finite part."""
    import os

    from elsync.errors import SimulationDiverged

    found = []
    for flag in ("1", "0"):
        os.environ["ELSYNC_JIT"] = flag
        try:
            with pytest.raises(SimulationDiverged) as info, warnings.catch_warnings():
                warnings.simplefilter("ignore")
                elsync.run("paper/nominal", scheme="dynamic", t_end=t_end, **overrides)
        finally:
            del os.environ["ELSYNC_JIT"]
        found.append((info.value.time, str(info.value), info.value.partial[signal].values))
    assert found[0][0] == found[1][0] and 0 < found[0][0] < before and found[0][1] == found[1][1]
    np.testing.assert_array_equal(found[0][2], found[1][2])
    if signal.startswith("leader"):
        assert "leader" in found[0][1]


def test_libraries_compiled_together_are_built_side_by_side(monkeypatch, tmp_path):
    """compile_many runs the compilers of its libraries at once (a split loop's leader and rest):
    both builds are under way together, or the barrier breaks; each library gives its own
    function's numbers, and one built in this process is not built again."""
    import threading

    import casadi as ca

    monkeypatch.setenv("ELSYNC_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x")
    funs = [ca.Function(f"f{k}_{tmp_path.name}", [x], [x * (k + 2.0)]) for k in range(2)]
    both = threading.Barrier(2, timeout=60)  # (a hang guard: the builds meet, or it breaks)
    build, names = jit._build, []

    def meeting(name, source, flags):
        names.append(name)
        both.wait()
        return build(name, source, flags)

    monkeypatch.setattr(jit, "_build", meeting)
    out = jit.compile_many([([f], None, "") for f in funs])
    assert sorted(names) == sorted(f.name() for f in funs)
    for k, (compiled, lib) in enumerate(out):
        assert lib is not None and float(compiled[0](3.0)) == 3.0 * (k + 2.0)
    monkeypatch.setattr(jit, "_build", lambda *a: pytest.fail("built again"))
    assert jit.compile_many([([funs[0]], None, "")])[0][1] == out[0][1]  # (in this process's memory)


@pytest.mark.skipif(not jit.FLAGS[-1].startswith("-Wl,-Bsymbolic"), reason="ELF only")
def test_a_library_runs_its_own_function_whatever_was_loaded_before(monkeypatch, tmp_path):
    """Every leader's pass is one exported name (elsync_lead) and its driver calls it: bound in
    its own library at link time, never to a same-named function of a library loaded earlier
    into the global namespace. Without that binding the first library's would run (shown here
    with the flag left out)."""
    import ctypes

    monkeypatch.setenv("ELSYNC_CACHE_DIR", str(tmp_path))
    export = '__attribute__((visibility("default")))'

    def library(value: int, flags: tuple[str, ...]):
        source = f"{export} int probe(void) {{ return {value}; }}\n{export} int probe_run(void) {{ return probe(); }}\n"
        return jit.build_library(f"probe{value}", source, flags)

    first = ctypes.CDLL(str(library(1, jit.FLAGS)), mode=ctypes.RTLD_GLOBAL)
    assert first.probe_run() == 1
    assert ctypes.CDLL(str(library(2, jit.FLAGS))).probe_run() == 2
    assert ctypes.CDLL(str(library(3, jit.FLAGS[:-1]))).probe_run() == 1  # (the interposed one)


def test_two_builds_of_one_library_at_once_run_the_compiler_once(monkeypatch, tmp_path):
    """Processes (here threads, each its own lock) that need the same library at the same
    time: the first compiles it, the other waits for it and loads it (a sweep's workers starting
    on one structure compiled it each)."""
    import subprocess
    import threading

    pytest.importorskip("fcntl")  # (elsewhere each compiles, as before)
    monkeypatch.setenv("ELSYNC_CACHE_DIR", str(tmp_path))
    run, calls = subprocess.run, []

    def slow(*args, **kwargs):  # (the first compiler still running when the second build asks)
        calls.append(args[0])
        threading.Event().wait(0.5)
        return run(*args, **kwargs)

    monkeypatch.setattr(jit.subprocess, "run", slow)
    source = '__attribute__((visibility("default"))) int probe(void) { return 7; }\n'
    both, out = threading.Barrier(2, timeout=60), []

    def build():
        both.wait()
        out.append(jit.build_library(f"once_{tmp_path.name}", source))

    threads = [threading.Thread(target=build, daemon=True) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert len(calls) == 1 and len(out) == 2 and out[0] == out[1] and out[0].is_file()
    assert not list(tmp_path.rglob("*.lock"))  # (taken away once the library is there)


def test_work_given_while_compiling_is_done_while_the_compilers_run_once_and_not_without_them(monkeypatch):
    """``while_compiling(work)``: ``work()`` runs in this thread while the C compilers started
    in the block run (here a compiler that waits for it: were it done after them, the compile
    would time out), at most once, and not where nothing is compiled (the library in memory)."""
    import threading

    import casadi as ca

    if not jit.jit_enabled():
        pytest.skip("compiling is off (ELSYNC_JIT=0)")
    done = threading.Event()
    built = []

    def build(name, source, flags):  # (a compiler that finishes only once the work is done)
        built.append(done.wait(10.0))
        return RuntimeError("no compiler here")

    monkeypatch.setattr(jit, "_build", build)
    monkeypatch.setattr(jit, "_warned", set())  # (what was said instead: this test's own)
    x = ca.SX.sym("x")
    calls = []

    def work():
        calls.append(threading.current_thread() is threading.main_thread())
        done.set()

    with warnings.catch_warnings(), jit.while_compiling(work):
        warnings.simplefilter("ignore")  # (the virtual machine instead: said once)
        jit.compile_many([([ca.Function("elsync_test_meanwhile", [x], [2 * x])], None, "")])
        jit.compile_many([([ca.Function("elsync_test_meanwhile_2", [x], [3 * x])], None, "")])
    assert built == [True, True] and calls == [True]
    assert not jit._meanwhile.work
    digest = jit._digest("", jit.FLAGS)
    monkeypatch.setitem(jit._memory, digest, ([], None))
    monkeypatch.setattr(jit, "_digest", lambda source, flags: digest)
    with jit.while_compiling(work):
        jit.compile_many([([ca.Function("elsync_test_meanwhile_3", [x], [4 * x])], None, "")])
    assert calls == [True]


def test_a_damaged_library_in_the_cache_is_built_again(monkeypatch, tmp_path):
    """A cached library overwritten (a full disk, a copy cut short) stopped every run with
    CasADi's "Cannot load shared library" until removed by hand: whichever way a new process
    loads it (a structure's by its tag, a function's by its source, a C library of its own), it
    is removed and built again, and gives its function's numbers."""
    import os
    import subprocess
    import sys

    monkeypatch.setenv("ELSYNC_CACHE_DIR", str(tmp_path))
    script = """if True:
        import ctypes, casadi as ca
        from elsync.sim import compile as jit
        x = ca.SX.sym("x")
        fun = ca.Function("g_damaged", [x], [3.0 * x])
        source = '__attribute__((visibility("default"))) int probe(void) { return 7; }'
        tagged = jit.load_tagged([fun.name()], "tag-of-g")
        (compiled, lib), = jit.compile_many([([fun], "tag-of-g", "")])
        probe = ctypes.CDLL(str(jit.build_library("probe7", source))).probe()
        print(tagged is None, float(compiled[0](2.0)), probe, lib.name)
    """
    first = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout.split()
    assert first[:3] == ["True", "6.0", "7"]  # (nothing tagged yet; built)
    libraries = sorted(tmp_path.rglob("*.so"))
    assert len(libraries) == 3  # (the function's, its tagged copy, the probe's)
    for lib in libraries:
        lib.write_bytes(b"x\n")  # (damaged: another process's files, not mapped here)
    again = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert again.returncode == 0, again.stderr[-2000:]
    assert again.stdout.split() == ["True", "6.0", "7", first[3]] and "Cannot load" not in again.stderr
    assert all(os.path.getsize(lib) > 1000 for lib in libraries)  # (built again where they were)
