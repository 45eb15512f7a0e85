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


@pytest.mark.parametrize(
    "shape", [((3, 5), (5, 4)), ((3, 5), (5,)), ((1, 1), (1, 2)), ((6, 2), (2,))]
)
def test_matmul_matches_numpy(shape):
    """Traced, NumPy-constant and batched operands; constants with zero rows and columns."""
    rng = np.random.default_rng(len(shape[0]) + shape[0][0])
    A = rng.normal(size=shape[0])
    B = rng.normal(size=shape[1])
    A[0] = 0.0  # a zero row of a constant A is skipped, not dropped from the result
    B[-1] = 0.0
    with jax.enable_x64(True):
        ref = A @ B
        for a, b in [(jnp.asarray(A), jnp.asarray(B)), (A, jnp.asarray(B)), (jnp.asarray(A), B)]:
            out = np.asarray(la.matmul(a, b))
            assert out.shape == ref.shape
            np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)
        batch = jax.vmap(la.matmul)(
            jnp.asarray(np.stack([A, 2 * A])), jnp.asarray(np.stack([B, B]))
        )
        np.testing.assert_allclose(np.asarray(batch), np.stack([ref, 2 * ref]), rtol=1e-12)
        # an all-zero constant gives zeros of the right shape
        np.testing.assert_array_equal(
            np.asarray(la.matmul(np.zeros(shape[0]), jnp.asarray(B))), 0 * ref
        )
    with pytest.raises(ValueError, match="do not match"):
        la.matmul(jnp.ones((3, 4)), jnp.ones(5))


def test_small_sum_and_all_finite():
    rng = np.random.default_rng(1)
    for n in (1, 2, 5, 16, 40):  # 40: past the unrolled size, jnp.sum
        x = rng.normal(size=n)
        with jax.enable_x64(True):
            np.testing.assert_allclose(float(la.small_sum(jnp.asarray(x))), x.sum(), rtol=1e-12)
    x = jnp.asarray(rng.normal(size=(2, 3)), jnp.float32)
    assert float(la.small_sum(x)) == pytest.approx(float(jnp.sum(x)), rel=1e-6)
    big = jnp.ones(40)
    assert bool(la.all_finite(x, jnp.float32(3e38) * jnp.ones(3), big))  # no overflow
    for bad in (jnp.nan, jnp.inf, -jnp.inf):
        assert not bool(la.all_finite(x, jnp.asarray([1.0, bad, 2.0])))
        assert not bool(la.all_finite(big.at[7].set(bad)))
    batched = jax.vmap(la.all_finite)(jnp.asarray([[1.0, 2.0], [1.0, jnp.nan]]))
    np.testing.assert_array_equal(np.asarray(batched), [True, False])
