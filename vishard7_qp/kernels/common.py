"""What every compiled module of the tick shares: the decorator and the feature layout."""

from __future__ import annotations

from numba import njit

#: Compiled once and cached on disk; IEEE arithmetic (a division by zero gives inf or
#: NaN, which the callers' checks catch, instead of raising inside the control loop).
_kernel = njit(cache=True, error_model="numpy", nogil=True)

#: Columns of ``feat``; F_K: obstacle factor k, F_DU: du/dr, F_DRIFT: ḋ_o [m/s].
FEAT_COLS, F_K, F_DU, F_DRIFT = 10, 7, 8, 9

#: Pair kinds of the compiled features: VISHARD7's closed-form pairs on link 4, and
#: the primitive shapes of any serial arm against spheres (:mod:`.shapes`).
PAIR_COLUMN, PAIR_ARM, PAIR_POINT, PAIR_ARM_POINT, PAIR_PRIMITIVE = 0, 1, 2, 3, 4
