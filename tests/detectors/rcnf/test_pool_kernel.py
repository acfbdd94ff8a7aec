"""The per-point kernel builds where a C++ compiler is, refuses what it does not take, and its
absence leaves the layer working (as Python chunks) with a warning that says why."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from rcnf_gym.detectors.rcnf import pool_kernel
from rcnf_gym.detectors.rcnf.point_pool import pooled_relu_linear

needs_compiler = pytest.mark.skipif(
    shutil.which("c++") is None, reason="no C++ compiler on this machine: nothing to build"
)


@pytest.fixture
def fresh_loader(monkeypatch):
    """The loader as before its first call (the built module stays in torch's cache)."""
    monkeypatch.setattr(pool_kernel, "_loaded", None)


@needs_compiler
def test_the_kernel_builds_and_computes_the_layer():
    kernel = pool_kernel.load_kernel()
    assert kernel is not None
    width = kernel.width_multiple(False)
    assert width in (8, 16) and kernel.width_multiple(True) == width // 2
    torch.manual_seed(0)
    x, w, b, f = torch.randn(5, 9, 2), torch.randn(width, 2), torch.randn(width), torch.randn(5, width)
    torch.testing.assert_close(kernel.forward(x, w, b, f), torch.relu(x @ w.T + b + f[:, None]).mean(1))
    torch.testing.assert_close(kernel.forward(x, w, b, x.new_empty(0)), torch.relu(x @ w.T + b).mean(1))


@needs_compiler
@pytest.mark.parametrize(
    ("x", "w", "match"),
    [
        (torch.randn(4, 7, 3), torch.randn(16, 3), r"expected x \(F, N, 2\)"),
        (torch.randn(4, 7, 2), torch.randn(12, 2), "width 12 is not a multiple of"),
        (torch.randn(4, 7, 2).double(), torch.randn(16, 2), "of x's dtype"),
        (torch.randn(4, 7, 2).int(), torch.randn(16, 2).int(), "expected float32 or float64"),
    ],
)
def test_the_kernel_names_what_it_does_not_take(x, w, match):
    kernel = pool_kernel.load_kernel()
    with pytest.raises(RuntimeError, match=match):
        kernel.forward(x, w, torch.zeros(w.shape[0], dtype=w.dtype), x.new_empty(0))


@needs_compiler
def test_a_frame_of_the_wrong_shape_is_refused():
    kernel = pool_kernel.load_kernel()
    x, w, b = torch.randn(4, 7, 2), torch.randn(16, 2), torch.randn(16)
    with pytest.raises(RuntimeError, match=r"expected frame \(F, H\) = \(4, 16\)"):
        kernel.forward(x, w, b, torch.randn(3, 16))


def test_switched_off_the_layer_runs_as_chunks(fresh_loader, monkeypatch, recwarn):
    monkeypatch.setenv("RCNF_POOL_KERNEL", "0")
    assert pool_kernel.load_kernel() is None
    x, w, b = torch.randn(3, 7, 2), torch.randn(16, 2, requires_grad=True), torch.randn(16)
    assert not pool_kernel.kernel_fits(x, w, b, None)
    torch.testing.assert_close(pooled_relu_linear(x, w, b), torch.relu(x @ w.T + b).mean(1))
    assert not recwarn.list  # switched off on purpose: nothing to warn about


def test_without_a_compiler_it_warns_and_keeps_the_chunks(fresh_loader, monkeypatch):
    monkeypatch.setenv("CXX", "no-such-compiler-here")
    with pytest.warns(UserWarning, match="no C.. compiler .'no-such-compiler-here'. found"):
        assert pool_kernel.load_kernel() is None
    x, w, b = torch.randn(3, 7, 2), torch.randn(16, 2), torch.randn(16)
    torch.testing.assert_close(pooled_relu_linear(x, w, b), torch.relu(x @ w.T + b).mean(1))


def test_avx2_is_asked_for_only_where_the_cpu_has_it(monkeypatch):
    monkeypatch.setattr(pool_kernel, "_cpu_flags", lambda: {"sse2", "avx2", "fma"})
    assert {"-mavx2", "-mfma"} <= set(pool_kernel.compile_flags())
    monkeypatch.setattr(pool_kernel, "_cpu_flags", lambda: {"sse2", "avx"})
    assert "-mavx2" not in pool_kernel.compile_flags()


def test_a_lock_left_by_a_killed_build_is_removed_and_a_fresh_one_kept(tmp_path):
    import os
    import time

    lock = tmp_path / "lock"
    lock.touch()
    pool_kernel._remove_stale_lock(lock)
    assert lock.exists()  # another process may be building right now
    old = time.time() - pool_kernel.STALE_LOCK_S - 60
    os.utime(lock, (old, old))
    with pytest.warns(UserWarning, match="left 16 minutes ago by a build that did not finish"):
        pool_kernel._remove_stale_lock(lock)
    assert not lock.exists()


def test_the_ninja_package_is_found_without_the_venv_on_path(monkeypatch, tmp_path):
    import ninja

    monkeypatch.setenv("PATH", str(tmp_path))  # an empty folder: no ninja, venv not active
    pool_kernel._find_ninja()
    assert shutil.which("ninja") == str(Path(ninja.BIN_DIR) / "ninja")


@needs_compiler
def test_on_two_threads_the_blocks_add_up_to_the_same_gradients():
    """The backward pass splits the frames into one block per thread, each with its own share of
    W's gradient; the shares must add up to the one-thread figure."""
    kernel = pool_kernel.load_kernel()
    torch.manual_seed(5)
    x, w, b, f = torch.randn(70, 9, 2), torch.randn(16, 2), torch.randn(16), torch.randn(70, 16)
    g = torch.randn(70, 16)
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = kernel.backward(g, x, w, b, f, True)
        torch.set_num_threads(2)
        two = kernel.backward(g, x, w, b, f, True)
        out_two = kernel.forward(x, w, b, f)
    finally:
        torch.set_num_threads(before)
    for a, r in zip(two, one, strict=True):
        torch.testing.assert_close(a, r)
    torch.testing.assert_close(out_two, torch.relu(x @ w.T + b + f[:, None]).mean(1))
