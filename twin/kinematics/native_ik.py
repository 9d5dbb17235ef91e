"""The magnet-pose IK's 1-D search as a compiled kernel (``twin/kinematics/native/magnet_ik.c``, docs/ik.md
section 8): the brackets, polished roots and joints of ``MagnetIK`` without numpy's per-call cost, which is what a
single target pays on the numpy path.

The C source is built on first use into ``$MAGTWIN_HOME/cache/ik/<key>/`` (``twin.core.native``) and loaded with
ctypes; it needs nothing but libm. Without a compiler, or with ``MAGTWIN_IK_ENGINE=python``, nothing is built and
``MagnetIK`` runs its numpy path, the reference the kernel is tested against; ``ik_engine()`` says which is in use.
"""
from __future__ import annotations

import ctypes
import os
from pathlib import Path

import numpy as np

from twin.core import native

SOURCE = Path(__file__).with_name("native") / "magnet_ik.c"
LIBRARY_NAME = "libmagtwin_magnet_ik.so"
MAX_PSI = 512  # the C file's MAX_PSI: a finer 1-D grid runs on the numpy path
LOCAL_CAP = 1024  # brackets one target may have (the C file's buffer); more: that target runs on the numpy path
ROWS_PER_TARGET = 8  # the output buffer's first guess (a target has 2-8 roots; the kernel resumes when it is full)


_double_p = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
_int_p = np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS")


def ik_engine() -> str:
    """``"native"`` when the compiled IK kernel is built and loaded in this process, else ``"python"``."""
    return "native" if kernel() is not None else "python"


def kernel():
    """The loaded kernel's solve function (built first if needed), or None; ``unavailable_reason`` says why."""
    return _loaded.get()


def unavailable_reason() -> str | None:
    return _loaded.reason()


def _build_and_load():
    if os.environ.get("MAGTWIN_IK_ENGINE", "").lower() == "python":
        return None, "MAGTWIN_IK_ENGINE=python"
    cc = native.compiler()
    if cc is None:
        return None, "no C compiler (set CC, or install cc/gcc/clang)"
    path = native.cache_dir("ik", SOURCE, cc) / LIBRARY_NAME
    if not path.exists():
        problem = native.build_library(cc, SOURCE, path, [], [])
        if problem:
            return None, problem
    try:
        fn = ctypes.CDLL(str(path)).magnet_ik_solve
    except (OSError, AttributeError) as err:
        return None, f"the IK kernel {path} does not load: {err}"
    fn.restype = ctypes.c_int
    fn.argtypes = [_double_p, ctypes.c_int, ctypes.c_int, ctypes.c_int, _double_p, _double_p, ctypes.c_int,
                   ctypes.c_int, _int_p, _int_p, _double_p, _double_p, ctypes.POINTER(ctypes.c_int)]
    return fn, None


def roots(constants: np.ndarray, n_psi: int, centres: np.ndarray, axes: np.ndarray, local_cap: int | None = None):
    """Every bracket's polished root for targets (centres, unit axes (N, 3), base frame): (target (M,), branch
    (M,), q (M, 6) in the closed form's turned angles, residual |f| (M,)); a target the kernel leaves to the numpy
    path has one row with branch -1. ``constants``: ``MagnetIK.native_constants``."""
    solve = kernel()
    if solve is None:
        raise RuntimeError(f"the IK kernel is not available: {unavailable_reason()}")
    c, a = (np.ascontiguousarray(x, np.float64).reshape(-1, 3) for x in (centres, axes))
    local_cap = LOCAL_CAP if local_cap is None else min(int(local_cap), LOCAL_CAP)
    n, start, parts = len(c), 0, []
    cap = max(ROWS_PER_TARGET * n, 64)
    nxt = ctypes.c_int(0)
    while start < n or not parts:
        t, b = np.empty(cap, np.int32), np.empty(cap, np.int32)
        q, r = np.empty((cap, 6)), np.empty(cap)
        rows = solve(np.ascontiguousarray(constants, np.float64), n_psi, n, start, c, a, cap, local_cap, t, b, q, r,
                     ctypes.byref(nxt))
        parts.append((t[:rows], b[:rows], q[:rows], r[:rows]))
        if nxt.value == start and start < n:  # one target needs more rows than the buffer: grow it
            cap *= 4
        start = nxt.value
    target, branch, q, residual = (np.concatenate(p) for p in zip(*parts))
    return target.astype(np.intp), branch.astype(np.intp), q, residual


_loaded = native.LoadedOnce(_build_and_load)  # the kernel's solve function (or None) and why not
