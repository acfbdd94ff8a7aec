"""The C++ code of RC-NF, built on first use: the fused per-point kernel behind
:func:`~rcnf_gym.detectors.rcnf.point_pool.pooled_relu_linear` and the native scorer.

``point_pool.cpp`` computes ``mean_n relu(x_n W^T + b + f)`` and its gradients in one pass over the
points, with the weights of a block of hidden units in vector registers, and never writes the
``(frames, points, H)`` activation. ``folded_flow.cpp`` is the flow's inference form as one loop a
window (:mod:`~rcnf_gym.detectors.rcnf.native`). Both are one module, built with
``torch.utils.cpp_extension`` (a C++ compiler and ninja; about 1.5 minutes once, then loaded from
torch's extension cache, ``$TORCH_EXTENSIONS_DIR``). Where it cannot be built, or with
``RCNF_POOL_KERNEL=0``, the layer keeps its Python chunks and windows are scored through ONNX
Runtime or TorchScript, with a warning that says why.

>>> kernel = load_kernel()   # None where no compiler is found
>>> kernel is None or kernel.width_multiple(False) in (8, 16)
True
"""

from __future__ import annotations

import os
import shutil
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import torch

SOURCES = [Path(__file__).with_name(name) for name in ("point_pool.cpp", "folded_flow.cpp")]
NAME = "rcnf_kernels"
STALE_LOCK_S = 15 * 60
_loaded: Any = None  # the module once built, False once it has failed


def _cpu_flags() -> set[str]:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def compile_flags() -> list[str]:
    """``-O3`` with fused multiply-adds, and AVX2 where this CPU has it (the cache rebuilds when they change)."""
    flags = ["-O3", "-ffp-contract=fast", "-Wno-psabi"]
    cpu = _cpu_flags()
    if {"avx2", "fma"} <= cpu:
        flags += ["-mavx2", "-mfma"]
    return flags


def load_kernel() -> Any | None:
    """The built kernel module, or ``None`` (warned once) where it cannot be built or is switched off."""
    global _loaded
    if _loaded is None:
        _loaded = _build() or False
    return _loaded or None


def _build() -> Any | None:
    if os.environ.get("RCNF_POOL_KERNEL", "1") == "0":
        return None
    compiler = os.environ.get("CXX", "c++")
    if shutil.which(compiler) is None:
        warnings.warn(
            f"rcnf_gym: no C++ compiler ({compiler!r}) found, so RCPQNet's per-point layer runs as "
            "Python chunks (training about 1.5x slower) and RC-NF scores through ONNX Runtime or "
            "TorchScript (2.7x-10x slower at batch 1); install g++ to build its C++ code",
            stacklevel=3,
        )
        return None
    _find_ninja()
    from torch.utils import cpp_extension

    try:  # a private helper; it only decides what to say and whether a lock is stale
        build_dir = Path(cpp_extension._get_build_directory(NAME, False))
    except Exception:
        build_dir = None
    if build_dir is not None:
        _remove_stale_lock(build_dir / "lock")
        if not any(build_dir.glob(f"{NAME}*.so")):
            print(
                "rcnf_gym: building RC-NF's C++ code (once, 1-2 minutes)",
                file=sys.stderr,
                flush=True,
            )
    try:
        return cpp_extension.load(
            name=NAME, sources=[str(p) for p in SOURCES], extra_cflags=compile_flags(), verbose=False
        )
    except Exception as exc:  # a compiler error, a missing ninja or Python.h: keep the chunks
        warnings.warn(
            f"rcnf_gym: RC-NF's C++ code could not be built ({type(exc).__name__}: {exc}); "
            "its per-point layer runs as Python chunks (training about 1.5x slower) and it scores "
            "through ONNX Runtime or TorchScript",
            stacklevel=3,
        )
        return None


def _find_ninja() -> None:
    """torch runs ``ninja`` from ``PATH``: the ``ninja`` package's own, where the venv is not active."""
    if shutil.which("ninja") is None:
        try:
            import ninja
        except ImportError:
            return
        os.environ["PATH"] = os.pathsep.join([ninja.BIN_DIR, os.environ.get("PATH", "")])


def _remove_stale_lock(lock: Path) -> None:
    """A build that was killed leaves torch's lock file behind, and every later load would wait on
    it for ever: one older than ``STALE_LOCK_S`` is removed (a build takes 1-2 minutes)."""
    try:
        age = time.time() - lock.stat().st_mtime
    except OSError:
        return
    if age > STALE_LOCK_S:
        warnings.warn(
            f"rcnf_gym: removing {lock}, left {age / 60:.0f} minutes ago by a build that did not finish",
            stacklevel=4,
        )
        lock.unlink(missing_ok=True)


def kernel_fits(
    x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor, frame: torch.Tensor | None
) -> bool:
    """Whether the kernel takes these inputs: 2-D points, float32/64 alike, a width it blocks evenly."""
    if x.shape[-1] != 2 or x.dtype not in (torch.float32, torch.float64):
        return False
    if any(t is not None and t.dtype != x.dtype for t in (weight, bias, frame)):
        return False
    kernel = load_kernel()
    if kernel is None:
        return False
    return weight.shape[0] % int(kernel.width_multiple(x.dtype == torch.float64)) == 0
