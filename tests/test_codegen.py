"""Generated C against the CasADi virtual machine, and the no-compiler fallback."""

import logging

import casadi as ca
import numpy as np
import pytest

from flightctl import codegen
from flightctl.config import load_vehicle
from flightctl.model import continuous_dynamics, rk4


def _vm_function():
    """Two mapped RK4 steps and a dense 13 x 26 output (small: compiles in a second)."""
    step = rk4(continuous_dynamics(load_vehicle("iris_sim")), 0.02)
    x, u, p = ca.MX.sym("x", 13, 2), ca.MX.sym("u", 4, 2), ca.MX.sym("p", 4)
    x_next = step.map(2)(x, u, p)
    return ca.Function("two_steps", [x, u, p], [x_next, ca.horzcat(x_next, x_next)])


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FLIGHTCTL_CACHE_DIR", str(folder))
        vm = _vm_function()
        library = codegen.compile_functions([vm], "test_steps")[vm.name()]
    assert list(folder.glob("test_steps_*.so")), "no library was built"
    return vm, library


def test_compiled_library_matches_the_virtual_machine(compiled):
    vm, library = compiled
    rng = np.random.default_rng(0)
    x = rng.normal(size=(13, 2))
    x[6:10] /= np.linalg.norm(x[6:10], axis=0)
    u, p = rng.uniform(0.2, 1.0, size=(4, 2)), np.array([0.01, -0.02, 0.005, 0.1])
    for a, b in zip(vm(x, u, p), library(x, u, p), strict=True):
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)


def test_buffered_call_writes_the_same_numbers_into_numpy(compiled):
    vm, library = compiled
    call = codegen.BufferedCall(library)
    x = np.array([[0, 0, 1, 0.5, 0, 0, 1, 0, 0, 0, 0.1, 0, 0],
                  [1, 0, 1, 0.0, 0.2, 0, 0.6, 0.8, 0, 0, 0, 0.3, 0]], dtype=float)
    call.inputs[0][:] = x          # (13, 2) column-major lands in numpy as (2, 13)
    call.inputs[1][:] = 0.7
    call.inputs[2][:] = [0, 0, 0, 0.2]
    call()
    x_next, wide = vm(x.T, np.full((4, 2), 0.7), [0, 0, 0, 0.2])
    np.testing.assert_allclose(call.outputs[0], np.array(x_next).T, atol=1e-14)
    np.testing.assert_allclose(call.outputs[1], np.array(wide).T, atol=1e-14)


def test_without_a_compiler_the_virtual_machine_runs_and_says_so(monkeypatch, caplog):
    monkeypatch.setenv("FLIGHTCTL_NO_CODEGEN", "1")
    vm = _vm_function()
    with caplog.at_level(logging.WARNING, logger="flightctl.codegen"):
        functions = codegen.compile_functions([vm], "test_fallback")
    assert functions[vm.name()] is vm
    assert "virtual machine" in caplog.text


def test_native_build_is_cached_apart_and_falls_back_to_portable(tmp_path, monkeypatch, caplog):
    """A `native` library is keyed on this CPU too (it may not run elsewhere), so it never
    shares a cache entry with the portable one; a compiler that refuses the native flags
    gets the portable build, with a warning, and the same numbers."""
    monkeypatch.setenv("FLIGHTCTL_CACHE_DIR", str(tmp_path))
    vm = _vm_function()
    codegen.compile_functions([vm], "test_native", native=True)
    codegen.compile_functions([vm], "test_native")
    assert len(list(tmp_path.glob("test_native_*.so"))) == 2
    assert codegen.cpu_identity()
    monkeypatch.setattr(codegen, "NATIVE_FLAGS", ("-O3", "-mno-such-flag-anywhere"))
    with caplog.at_level(logging.WARNING, logger="flightctl.codegen"):
        library = codegen.compile_functions([vm], "test_native", native=True)[vm.name()]
    assert "portably" in caplog.text
    assert len(list(tmp_path.glob("test_native_*.so"))) == 3
    x = np.tile(np.array([0, 0, 1, 0.5, 0, 0, 1, 0, 0, 0, 0.1, 0, 0.0])[:, None], (1, 2))
    u, p = np.full((4, 2), 0.6), np.zeros(4)
    for a, b in zip(vm(x, u, p), library(x, u, p), strict=True):
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)
