"""tools.tf32_emulation: TF32 rounding against a numpy reference, and which products the
emulation context rounds (DEFAULT-precision float32 products, matrix-matrix only for "gemm")."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tools.tf32_emulation import emulated_tf32, round_tf32


def _tf32_ref(x):
    """Round float32 values to a 10-bit mantissa in float64 arithmetic (np.rint: ties to even)."""
    mant, ex = np.frexp(np.asarray(x, np.float64))  # x = mant 2^ex, 0.5 <= |mant| < 1
    return np.ldexp(np.rint(mant * 2.0**11) / 2.0**11, ex).astype(np.float32)


def test_round_tf32_against_numpy():
    """TF32 rounding (10-bit mantissa, ties to even) against a frexp-based reference."""
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.standard_normal(2000) * 10.0 ** rng.uniform(-6, 6, 2000),
                        [1.0 + 2.0**-11, 1.0 + 3 * 2.0**-11, -0.0, 1e-40]]).astype(np.float32)
    ref = _tf32_ref(x)
    got = np.asarray(round_tf32(jnp.asarray(x)))
    normal = np.abs(x) >= np.finfo(np.float32).tiny
    np.testing.assert_array_equal(got[normal], ref[normal])
    assert got[-4] == 1.0 and got[-3] == np.float32(1.0 + 2.0**-9)  # ties to even, both ways
    assert np.all(np.abs(got - x)[normal] <= 2.0**-11 * np.abs(x)[normal])


def test_emulation_rounds_only_default_precision_products():
    """Under the context, a DEFAULT float32 matrix product equals the float64 product of the
    TF32-rounded operands; HIGHEST products, matrix-vector products in the "gemm" scope, and
    everything after the context exits stay exact float32."""
    rng = np.random.default_rng(0)
    A = rng.standard_normal((6, 5)).astype(np.float32)
    B = rng.standard_normal((5, 4)).astype(np.float32)
    v = rng.standard_normal(5).astype(np.float32)
    exact_AB = A.astype(np.float64) @ B.astype(np.float64)
    tf32_AB = _tf32_ref(A).astype(np.float64) @ _tf32_ref(B).astype(np.float64)
    assert np.abs(tf32_AB - exact_AB).max() > 1e-4  # the two references are told apart

    def mm(a, b):
        return a @ b

    def mm_highest(a, b):
        return jnp.matmul(a, b, precision=jax.lax.Precision.HIGHEST)

    with emulated_tf32("gemm"):
        np.testing.assert_allclose(jax.jit(mm)(A, B), tf32_AB, atol=1e-5)
        np.testing.assert_allclose(jax.jit(mm_highest)(A, B), exact_AB, atol=1e-5)
        np.testing.assert_allclose(jax.jit(mm)(A, v), A.astype(np.float64) @ v, atol=1e-5)
    with emulated_tf32("all"):
        np.testing.assert_allclose(jax.jit(mm)(A, v),
                                   _tf32_ref(A).astype(np.float64) @ _tf32_ref(v), atol=1e-5)
    np.testing.assert_allclose(jax.jit(mm)(A, B), exact_AB, atol=1e-5)  # restored on exit


def test_bad_scope_is_refused():
    with pytest.raises(ValueError, match="scope must be one of"):
        with emulated_tf32("matvec"):
            pass
