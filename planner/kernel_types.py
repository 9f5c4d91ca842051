"""The numba argument types of the compiled kernels' one signature each.

Every compiled kernel (:mod:`planner.kernels`, :mod:`planner.flow_kernels`,
:mod:`planner.constraint`) declares the one signature its callers use (``SIGNATURES`` of
its module: C-contiguous, aligned, writeable float64 / int64 / bool arrays; LAPACK's band
storage Fortran-ordered), so that a background build (:func:`planner.kernels.start_build`)
compiles exactly what the solves will call.
"""

from __future__ import annotations

from numba import types

f8, i8, b1 = types.float64, types.int64, types.boolean
F1, F2, F3, F4 = (types.Array(f8, d, "C") for d in (1, 2, 3, 4))
I1, I2 = types.Array(i8, 1, "C"), types.Array(i8, 2, "C")
B1 = types.Array(b1, 1, "C")
#: a Fortran-ordered matrix (LAPACK's band storage)
FF2 = types.Array(f8, 2, "F")
