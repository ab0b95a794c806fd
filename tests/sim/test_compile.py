import warnings

import numpy as np
import pytest

import elsync
from elsync.sim import compile as jit
from elsync.sim import loop as loop_module
from elsync.sim.run import _cache_clear


@pytest.fixture
def no_compiler(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("ELSYNC_CACHE_DIR", str(tmp_path / "cache"))
    saved = dict(jit._memory), dict(loop_module._compiled), jit._warned
    jit._memory.clear()
    loop_module._compiled.clear()
    _cache_clear()
    jit._warned = False
    yield
    jit._memory.update(saved[0])
    loop_module._compiled.clear()
    loop_module._compiled.update(saved[1])
    jit._warned = saved[2]
    _cache_clear()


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
    np.testing.assert_allclose(vm.tau.values, native.tau.values, rtol=0, atol=1e-10)
