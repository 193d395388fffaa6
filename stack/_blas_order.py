"""Scalar arithmetic for numba kernels that gives numpy's small-array answers bit for bit.

The control loop's compiled kernels (bumpers, body controller, motion capture) replace chains of
small numpy operations; to keep the crossings' results identical, their sums of products follow
the rounding order numpy uses here. Elementwise numpy arithmetic is IEEE-exact per operation and
numba does not contract ``a * b + c`` (no fastmath), so only the reductions matter:

* ``matmul`` of 2-D operands (BLAS ``gemm``, either operand transposed), 1-D ``dot`` and
  ``np.linalg.norm`` of a vector (``sqrt(dot(x, x))``): a fused multiply-add chain in index order,
  ``fma(a2, b2, fma(a1, b1, a0 * b0))`` (:func:`dot3`, :func:`dot4`);
* ``matmul`` of a row-major matrix with a column vector (BLAS ``gemv``, also stacked
  ``(N, 3, 3) @ (N, 3, 1)``): ``fma(a2, b2, fma(a0, b0, a1 * b1))`` (:func:`gemv3`);
* ``np.einsum("ij,ij->i", a, b)`` over 3 columns: ``(a0 b0 + a2 b2) + a1 b1`` (:func:`einsum3`);
* ``sum(axis=0)`` over rows, ``np.trace``, ``np.linalg.norm(x, axis=1)``: sequential, unfused.

These are the orders of the numpy 2.4 / OpenBLAS build on the project's machine (measured;
:func:`numpy_orders_match` checks them at run time). Another BLAS may round differently: the
kernels then still agree with numpy to ~1e-16 relative, only not bit for bit (the tests fall back
to a tolerance).
"""

from __future__ import annotations

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import cgutils, types
from numba.extending import intrinsic

__all__ = ["fma", "dot3", "dot4", "gemv3", "einsum3", "numpy_orders_match"]


@intrinsic
def fma(typingctx, a, b, c):  # pragma: no cover - compiled
    """``a * b + c`` with one rounding (LLVM's ``llvm.fma.f64``), float64 arguments."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(d, [d, d, d]), "llvm.fma.f64")
        return builder.call(fn, args)

    return sig, codegen


@nb.njit(cache=True, inline="always")
def dot3(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    """numpy's ``dot`` / ``gemm`` entry of 3 terms."""
    return fma(a2, b2, fma(a1, b1, a0 * b0))


@nb.njit(cache=True, inline="always")
def dot4(a0, a1, a2, a3, b0, b1, b2, b3):  # pragma: no cover - compiled
    """numpy's ``dot`` of 4 terms (``np.linalg.norm`` of a quaternion: ``sqrt(dot4(q, q))``)."""
    return fma(a3, b3, fma(a2, b2, fma(a1, b1, a0 * b0)))


@nb.njit(cache=True, inline="always")
def gemv3(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    """numpy's matrix-times-column-vector entry of 3 terms (``gemv``)."""
    return fma(a2, b2, fma(a0, b0, a1 * b1))


@nb.njit(cache=True, inline="always")
def einsum3(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    """``np.einsum("ij,ij->i")`` over 3 columns."""
    return (a0 * b0 + a2 * b2) + a1 * b1


@nb.njit(cache=True)
def _probe(A, B, v, out):  # pragma: no cover - compiled
    for i in range(3):
        for j in range(3):
            out[0, i, j] = dot3(A[i, 0], A[i, 1], A[i, 2], B[0, j], B[1, j], B[2, j])
        out[1, i, 0] = gemv3(A[i, 0], A[i, 1], A[i, 2], v[0], v[1], v[2])
        out[1, i, 1] = einsum3(A[i, 0], A[i, 1], A[i, 2], B[i, 0], B[i, 1], B[i, 2])
    out[1, 0, 2] = dot4(A[0, 0], A[0, 1], A[0, 2], A[1, 0], B[0, 0], B[0, 1], B[0, 2], B[1, 0])


def numpy_orders_match(samples: int = 200, seed: int = 0) -> bool:
    """Whether this numpy / BLAS rounds the module's reductions in the orders above (random
    samples; True on the project's machine)."""
    rng = np.random.default_rng(seed)
    out = np.empty((2, 3, 3))
    for _ in range(samples):
        A, B, v = rng.normal(size=(3, 3)), rng.normal(size=(3, 3)), rng.normal(size=3)
        _probe(A, B, v, out)
        if not (np.array_equal(out[0], A @ B) and np.array_equal(out[1, :, 0], A @ v)
                and np.array_equal(out[1, :, 1], np.einsum("ij,ij->i", A, B))
                and out[1, 0, 2] == np.array([A[0, 0], A[0, 1], A[0, 2], A[1, 0]]) @ np.array([B[0, 0], B[0, 1], B[0, 2], B[1, 0]])):
            return False
    return True
