"""What every compiled module of the tick shares: the decorator, the feature layout, the
pair kinds, the index families of the workspace arrays (``V``, ``prm``, ``info``), the
codes and tolerances a tick reports with, and the check of a tick's q and twist."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from numba import config, njit

#: Compiled once and cached on disk; IEEE arithmetic (a division by zero gives inf or
#: NaN, which the callers' checks catch, instead of raising inside the control loop).
_kernel = njit(cache=True, error_model="numpy", nogil=True)
#: The same, for small helpers that take arrays and run many times a tick (per pair, per
#: limb, per feature row) or once inside the tick: inlined into each caller by numba
#: (``inline="always"``: in numba's IR, before LLVM), so that a call does not pass each
#: array as a structure and count its references (40-90 ns a call here, measured; LLVM
#: inlined only some of them by itself). q̇ is bit-identical either way; compiling takes
#: as long (warm_up 158 s from an empty cache, both ways).
_inline = njit(cache=True, error_model="numpy", nogil=True, inline="always")


def strict_twin(kernel, ndim: int):
    """A dispatcher of ``kernel`` that compiles nothing after ``warm_up`` (which disables
    it): arguments of another type than those it was warmed up with raise TypeError at
    once, and the caller checks and converts them in Python. Under NUMBA_DISABLE_JIT=1
    (pure Python) the same refusal: TypeError unless its first two arguments are
    writable C-contiguous float64 arrays of ``ndim`` dimensions."""
    if not config.DISABLE_JIT:
        return _kernel(kernel.py_func)

    def strict(a, b, *rest):
        for x in (a, b):
            if not (type(x) is np.ndarray and x.dtype == np.float64 and x.ndim == ndim and x.flags.c_contiguous
                    and x.flags.writeable):
                raise TypeError(f"{kernel.__name__}: no compiled version for {type(x).__name__}")
        return kernel(a, b, *rest)

    return strict


#: The stamp, in numba's cache folder, of the kernel sources the cached code was built from.
CACHE_STAMP = "vishard7_qp-kernels.sha256"


def _cache_probe() -> None:
    """A function of this folder, for numba to say where it caches its kernels."""


def drop_stale_cache(sources: Path | None = None, folder: Path | None = None) -> bool:
    """Delete the cached kernels when any module of this folder changed since they were
    compiled; True when it did.

    numba keys a cached function on its own file only: a caller in :mod:`.ticks` keeps
    the code of a callee of :mod:`.constraints` it was compiled with, after that callee's
    file changed (measured: an edited damper row did not reach ``run_tick`` until the
    cache was emptied). So the cache is kept only for the exact sources of all the
    kernel modules (a SHA-256 over them), and emptied otherwise. Run once per process by
    :func:`check_cache`, before the first kernel is loaded (never at import). Where
    numba's cache folder cannot be found or written
    nothing is dropped (numba then recompiles or reads what it has, as without this).

    Args:
        sources: the folder of the kernel modules (default: this one).
        folder: numba's cache folder for them (default: where numba puts this one's).
    """
    files = sorted(Path(sources or Path(__file__).resolve().parent).glob("*.py"))
    digest = hashlib.sha256(b"".join(f.name.encode() + f.read_bytes() for f in files)).hexdigest()
    try:
        if folder is None:
            from numba.core.caching import FunctionCache

            folder = Path(FunctionCache(_cache_probe)._cache_path)
        stamp = folder / CACHE_STAMP
        if stamp.is_file() and stamp.read_text().strip() == digest:
            return False
        stems = {f.stem for f in files}
        for cached in list(folder.glob("*.nbi")) + list(folder.glob("*.nbc")):
            if cached.name.split(".", 1)[0] in stems:
                cached.unlink(missing_ok=True)
        folder.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest + "\n")
        return True
    except (ImportError, AttributeError, RuntimeError, OSError):
        return False


_CACHE_CHECKED: list[bool] = []


def check_cache() -> None:
    """:func:`drop_stale_cache` once per process: the first robot or warm-up calls it,
    before any kernel is loaded (importing the package touches no file)."""
    if not _CACHE_CHECKED:
        _CACHE_CHECKED.append(drop_stale_cache())

@_kernel
def copy_into(dst, src):
    """dst[k] = src[k] for every k of the vector ``dst``: what ``dst[:] = src`` does,
    without numba's general slice assignment (its broadcasting and overlap checks cost
    ~40 ns a call here, this loop ~2 ns for a 7-vector)."""
    for k in range(dst.shape[0]):
        dst[k] = src[k]


@_kernel
def inputs_ok(q, twist, limit):
    """True when every entry of q and twist is finite and within ±limit (the compiled
    tick's check of its inputs, and of anything placed from them before it)."""
    for x in q:
        if not abs(x) <= limit:
            return False
    for x in twist:
        if not abs(x) <= limit:
            return False
    return True


#: Columns of ``feat``; F_K: obstacle factor k, F_DU: du/dr, F_DRIFT: ḋ_o [m/s].
FEAT_COLS, F_K, F_DU, F_DRIFT = 10, 7, 8, 9

#: Columns of a compiled pair's parameter row (``params[j]`` of ``pair_features``), the
#: one layout the pairs' ``kernel_spec`` and the tick read: link 4's two arm lengths and
#: its own length, half width and handle-disc radius [m], then the pair's own:
PP_L2, PP_L3, PP_LENGTH, PP_HALF_WIDTH, PP_DISC = range(5)
#: PAIR_COLUMN: the column's box (lower, upper corner), its bounding radius, its centre [m]
PP_BOX_LO_X, PP_BOX_LO_Y, PP_BOX_HI_X, PP_BOX_HI_Y, PP_BOUND, PP_CENTER_X, PP_CENTER_Y = range(5, 12)
#: PAIR_POINT: the point [m]
PP_POINT_X, PP_POINT_Y = 5, 6
#: PAIR_ARM and PAIR_ARM_POINT: the shoulder P_op [m] and its velocity [m/s]; PAIR_ARM
#: the capsule's radius, start and end along the arm [m]; PAIR_ARM_POINT the reach of P_h
PP_SHOULDER_X, PP_SHOULDER_Y, PP_SHOULDER_VX, PP_SHOULDER_VY = 5, 6, 10, 11
PP_RADIUS, PP_ARM_START, PP_ARM_END = 7, 8, 9
PP_REACH = 7
N_PP = 12

#: Pair kinds of the compiled features: VISHARD7's closed-form pairs on link 4, and
#: the primitive shapes of any serial arm against spheres (:mod:`.shapes`).
PAIR_COLUMN, PAIR_ARM, PAIR_POINT, PAIR_ARM_POINT, PAIR_PRIMITIVE = 0, 1, 2, 3, 4


# Index families: each is unpacked from one range, whose last name is the family's size
# (a name added or dropped without changing the count raises at import).

# rows of V
(V_W, V_WINV, V_LOW, V_HIGH, V_VMAX, V_LASTQ, V_LASTQD, V_QDOT, V_QDOT0, V_QP0, V_SING, V_COLL, V_LB, V_UB,
 V_GP, V_N, V_WORK, V_AVAIL, NV_ROWS) = range(19)

# prm (constant parameters of a resolver; P_SAME_MOTION: the largest |Δq| of a joint
# between two ticks of one motion [rad or m], beyond which the least-change term and the
# per-tick bound do not apply; P_DEFER: a general backend's tick, whose damped ticks are
# left to the caller, which runs them again with the structural solve; P_QP: 1 for the
# QP's tick (rows, bounds, the structural solve), 0 for gradient projection — a constant
# of the resolver, not an argument of each call: numba's dispatcher types a Python bool
# argument on a slow path, ~100-150 ns a call here; P_MAXJUMP: the device's reach in one
# tick, qp.max_qdot_jump, which bounds every level of the priority order, safety's too)
(P_SING_JOINT, P_K_SA, P_ESCAPE, P_RADIUS, P_K_CA, P_DMIN, P_DMAX, P_THRESH, P_LAMMAX, P_DGAIN, P_DSAFE,
 P_SDAMP, P_SINF, P_SSAFE, P_SXI, P_LGAIN, P_RETURN, P_MAXCHANGE, P_SAME_MOTION, P_NULLSPACE, P_SOFT,
 P_SHORTFALL, P_RATE_LIN, P_RATE_ANG, P_RECOVER, P_EXACT, P_DT, P_CHANGE, P_MANIP, P_DEFER, P_QP,
 P_MAXJUMP, N_PRM) = range(33)

# info (outputs of a tick)
# (I_MOTION: within one motion, where the least-change term and the per-tick bound apply;
# I_RATEBOX: the per-tick bound is in V_LB/V_UB; I_DROPPED: the bits of the priority
# levels that gave way, :data:`.relaxation.PRIORITY_ORDER`)
(I_CSA, I_LAM, I_MANIP, I_CODE, I_EQ, I_INEQ, I_BND, I_RATEBOX, I_ACTIVE,
 I_HAS_LAST, I_CHANGE, I_DROPPED, I_ALPHA_LIN, I_ALPHA_ANG, I_STILL, I_HARD, I_RHO, I_MOTION, N_INFO) = range(19)

# I_CODE values
(CODE_GP, CODE_SOLVED, CODE_DAMPED, CODE_NEED_SOFT, CODE_NEED_GENERAL, CODE_SINGULAR, CODE_RELAXED,
 CODE_DAMPED_SOFT, CODE_BAD_INPUT) = range(9)

#: A solution is accepted when the equality, damper and bound residuals are within this.
ACCEPT_TOL = 1e-6
