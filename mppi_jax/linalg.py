"""Small dense linear algebra unrolled into elementwise operations.

The matrices of Eq 3 are tiny (``nv x nv`` with ``nv`` of 5 or 6, ``nc x nc`` with ``nc`` of
3) and come in batches (one per MPPI sample). Under ``vmap`` on a CPU, ``jax.scipy.linalg``
lowers every batched factorisation and triangular solve to a LAPACK call per matrix, whose
fixed cost dominates at this size. Written out entry by entry, with the matrix size static,
the same algorithms become a few hundred scalar operations per matrix that XLA fuses into a
handful of loops over the whole batch (and into plain elementwise kernels on a GPU).

These functions take one matrix (``vmap`` them for a batch); Python loops run at trace time
over the static size, so they suit sizes up to a dozen or so.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["cholesky", "cho_solve", "solve_spd", "solve_psd", "matmul", "small_sum", "all_finite"]


#: Arrays of up to this many entries are summed by :func:`small_sum` as a chain of additions.
SMALL_SUM_MAX = 16


def _tiny(dtype) -> float:
    return float(jnp.finfo(dtype).tiny)


def _factor(A: jax.Array, drop_rtol: float | None):
    """Lower Cholesky factor as a list of rows of scalars, and its diagonal's inverse.

    With ``drop_rtol``, a pivot at or below ``drop_rtol * A_jj`` (a row that depends on the
    rows before it, or a zero row) is dropped: its column of ``L`` is zero and its inverse
    pivot is 0, so the solve gives that unknown the value 0.
    """
    n = A.shape[-1]
    L = [[None] * n for _ in range(n)]
    inv = [None] * n
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d = d - L[j][k] * L[j][k]
        if drop_rtol is None:
            r = jax.lax.rsqrt(d)
        else:
            keep = d > drop_rtol * A[j, j] + _tiny(A.dtype)
            r = jnp.where(keep, jax.lax.rsqrt(jnp.where(keep, d, 1.0)), 0.0)
        inv[j] = r
        L[j][j] = d * r
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i][j] = s * r
    return L, inv


def _solve_factored(L, inv, B: jax.Array) -> jax.Array:
    """Solves ``L L^T X = B`` for ``B`` of shape ``(n,)`` or ``(n, m)``."""
    n = len(inv)
    y = [None] * n
    for i in range(n):  # forward: L y = B
        s = B[i]
        for k in range(i):
            s = s - L[i][k] * y[k]
        y[i] = s * inv[i]
    x = [None] * n
    for i in reversed(range(n)):  # backward: L^T x = y
        s = y[i]
        for k in range(i + 1, n):
            s = s - L[k][i] * x[k]
        x[i] = s * inv[i]
    return jnp.stack(x)


def cholesky(A: jax.Array) -> jax.Array:
    """Lower Cholesky factor of a symmetric positive definite ``(n, n)`` matrix."""
    L, _ = _factor(A, None)
    zero = jnp.zeros((), A.dtype)
    return jnp.stack(
        [jnp.stack([L[i][j] if j <= i else zero for j in range(len(L))]) for i in range(len(L))]
    )


def cho_solve(L: jax.Array, B: jax.Array) -> jax.Array:
    """Solves ``L L^T X = B`` given the lower factor ``L`` from :func:`cholesky`."""
    n = L.shape[-1]
    rows = [[L[i, j] for j in range(n)] for i in range(n)]
    inv = [1.0 / L[i, i] for i in range(n)]
    return _solve_factored(rows, inv, B)


def solve_spd(A: jax.Array, B: jax.Array) -> jax.Array:
    """Solves ``A X = B`` for symmetric positive definite ``A`` ``(n, n)`` by Cholesky.

    ``B`` is ``(n,)`` or ``(n, m)``. One factorisation serves all right-hand sides.
    """
    L, inv = _factor(A, None)
    return _solve_factored(L, inv, B)


def solve_psd(A: jax.Array, B: jax.Array, drop_rtol: float) -> jax.Array:
    """Solves ``A X = B`` for symmetric positive semi-definite ``A``, dropping dependent rows.

    Cholesky with pivots dropped: an unknown whose row of ``A`` depends on the rows before
    it (pivot below ``drop_rtol`` times its diagonal entry; a zero row too) gets the value
    0, and the others solve the system without it. For a consistent system (``B`` in the
    range of ``A``) this is an exact solution; unlike the pseudo-inverse it is not always
    the one of least norm. Never NaN for finite input.
    """
    L, inv = _factor(A, drop_rtol)
    return _solve_factored(L, inv, B)


def matmul(A, B):
    """``A @ B`` for small ``A`` ``(m, k)`` and ``B`` ``(k,)`` or ``(k, n)``, without a ``dot``.

    Written as sums of scalar-times-vector products (rows of ``B``, or columns of ``A`` for
    a vector ``B``), so that on a GPU it fuses with its neighbours instead of being a batched
    ``dot`` kernel of its own. Either operand may be a NumPy constant: its exact zeros are
    skipped (a selection matrix such as the actuation map costs no multiplications).
    """
    m, k = np.shape(A)
    if np.shape(B)[0] != k:
        raise ValueError(f"matmul: shapes {np.shape(A)} and {np.shape(B)} do not match.")
    dtype = jnp.result_type(A, B)
    const_a, const_b = isinstance(A, np.ndarray), isinstance(B, np.ndarray)

    def is_zero(x, const):
        return const and not np.any(x)

    def total(terms, shape):
        terms = [t for t in terms if t is not None]
        if not terms:
            return jnp.zeros(shape, dtype)
        out = terms[0]
        for t in terms[1:]:
            out = out + t
        return jnp.asarray(out, dtype)

    if np.ndim(B) == 1:
        # sum_r A[:, r] * B[r]
        terms = []
        for r in range(k):
            col, b = A[:, r], B[r]
            skip = is_zero(col, const_a) or is_zero(b, const_b)
            terms.append(None if skip else col * b)
        return total(terms, (m,))
    # row i of the product: sum_r A[i, r] * B[r, :]
    rows_b = [B[r] for r in range(k)]
    out = []
    for i in range(m):
        terms = []
        for r in range(k):
            a = A[i, r]
            skip = is_zero(a, const_a) or is_zero(rows_b[r], const_b)
            terms.append(None if skip else a * rows_b[r])
        out.append(total(terms, (np.shape(B)[1],)))
    return jnp.stack(out)


def small_sum(x) -> jax.Array:
    """The sum of all entries of a small array (``SMALL_SUM_MAX``), as a chain of additions.

    Equal to ``jnp.sum(x)`` up to rounding; a reduction over so few entries is otherwise a
    kernel of its own on a GPU. Larger arrays go to ``jnp.sum``.
    """
    x = jnp.ravel(jnp.asarray(x))
    if x.size > SMALL_SUM_MAX:
        return jnp.sum(x)
    s = x[0]
    for i in range(1, x.size):
        s = s + x[i]
    return s


def all_finite(*xs) -> jax.Array:
    """Whether every entry of the small arrays ``xs`` is finite, without a reduction kernel.

    ``x * 0`` is 0 for a finite ``x`` and NaN for NaN or inf, so the sum of those products
    is 0 exactly when all are finite (no overflow is possible). Larger arrays go to
    ``jnp.isfinite`` and ``jnp.all``.
    """
    total = jnp.zeros((), jnp.result_type(*xs))
    for x in xs:
        if jnp.size(x) > SMALL_SUM_MAX:
            total = total + jnp.where(jnp.all(jnp.isfinite(x)), 0.0, jnp.nan)
        else:
            total = total + small_sum(jnp.asarray(x) * 0.0)
    return total == 0
