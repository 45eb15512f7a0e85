"""The unrolled small solves of mppi_jax.linalg against NumPy (float64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mppi_jax import linalg as la


def _spd(rng, n, batch):
    X = rng.normal(size=(batch, n, n))
    return X @ np.swapaxes(X, 1, 2) + 0.1 * np.eye(n)


@pytest.mark.parametrize("n", [1, 3, 6])
def test_cholesky_and_solves_match_numpy(n):
    rng = np.random.default_rng(n)
    A = _spd(rng, n, 8)
    B = rng.normal(size=(8, n, 4))
    b = rng.normal(size=(8, n))
    with jax.enable_x64(True):
        L = np.asarray(jax.vmap(la.cholesky)(jnp.asarray(A)))
        X = np.asarray(jax.vmap(la.solve_spd)(jnp.asarray(A), jnp.asarray(B)))
        x = np.asarray(jax.vmap(la.solve_spd)(jnp.asarray(A), jnp.asarray(b)))
        Y = np.asarray(jax.vmap(la.cho_solve)(jnp.asarray(L), jnp.asarray(B)))
    np.testing.assert_allclose(L, np.linalg.cholesky(A), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(X, np.linalg.solve(A, B), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(x, np.linalg.solve(A, b[..., None])[..., 0], rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(Y, X, rtol=1e-10, atol=1e-12)


def test_solve_psd_drops_dependent_and_zero_rows():
    """A Gram matrix J M J^T of rows [r0, r1, r0 + r1, 0, r2]: rows 2 and 3 are dropped (value
    0), the others solve the system exactly, and a consistent right-hand side is met."""
    rng = np.random.default_rng(0)
    r = rng.normal(size=(3, 6))
    J = np.stack([r[0], r[1], r[0] + r[1], np.zeros(6), r[2]])
    M = _spd(rng, 6, 1)[0]
    A = J @ M @ J.T
    b = A @ rng.normal(size=5)  # in the range of A
    with jax.enable_x64(True):
        x = np.asarray(la.solve_psd(jnp.asarray(A), jnp.asarray(b), 1e-10))
    assert np.all(np.isfinite(x))
    assert x[2] == 0.0 and x[3] == 0.0
    np.testing.assert_allclose(A @ x, b, rtol=1e-9, atol=1e-9)
    # Full rank: the same as a plain solve.
    A2 = _spd(rng, 4, 1)[0]
    b2 = rng.normal(size=4)
    with jax.enable_x64(True):
        x2 = np.asarray(la.solve_psd(jnp.asarray(A2), jnp.asarray(b2), 1e-10))
    np.testing.assert_allclose(x2, np.linalg.solve(A2, b2), rtol=1e-9)
