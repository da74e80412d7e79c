"""TF32 matrix products emulated on the CPU, to check float32 code for the GPU without one.

XLA:GPU computes float32 matrix products in TF32 on Ampere and later NVIDIA cards unless the
product's precision is raised (``jax.default_matmul_precision``, ``precision=`` of the op): the
operands are rounded to a 10-bit mantissa (relative error up to 2^-11, about 4.9e-4) and the
sums are kept in float32. The CPU always multiplies in full float32, so code that is accurate
on the CPU can fail on a GPU: the WBC QP does without full-precision products
(docs/benchmarks.md, section GPU).

``emulated_tf32(scope)`` is a context manager under which ``jax.lax.dot_general`` (which
``@``, ``jnp.matmul``, ``jnp.dot`` and ``jnp.einsum`` all reach) rounds its float32 operands to
TF32 whenever the product's precision is DEFAULT, as XLA:GPU does, and leaves products at HIGH
or HIGHEST exact. ``scope="gemm"`` rounds only matrix-matrix products (both operands keep a
free dimension, batch dimensions aside): the GEMM kernels are where XLA:GPU uses TF32, while it
may run small matrix-vector products as float32 reductions. ``scope="all"`` rounds every
float32 product, the pessimistic end. Functions must be traced inside the context (the caches
of jitted functions are cleared on entry and exit, so traces with exact products are not
reused).

It patches ``jax._src.lax.lax.dot_general``, a private name of JAX (present in jax 0.10 and
0.11): a diagnostic for tests and experiments, not for production code.
"""

from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
from jax._src.lax import lax as _lax_internal

SCOPES = ("gemm", "all")
_EXACT_DOT_GENERAL = _lax_internal.dot_general


def round_tf32(x):
    """float32 array -> the nearest values with a 10-bit mantissa (TF32), as float32.

    Round to nearest, ties to even; inf and NaN pass through.
    """
    bits = jax.lax.bitcast_convert_type(x, jnp.uint32)
    lsb = (bits >> 13) & 1
    bits = (bits + jnp.uint32(0x0FFF) + lsb) & jnp.uint32(0xFFFFE000)
    return jnp.where(jnp.isfinite(x), jax.lax.bitcast_convert_type(bits, jnp.float32), x)


def _is_default(precision):
    p = _lax_internal.canonicalize_precision(precision)
    return p is None or p == (jax.lax.Precision.DEFAULT, jax.lax.Precision.DEFAULT)


def _is_gemm(lhs, rhs, dimension_numbers):
    (lc, rc), (lb, rb) = dimension_numbers
    return (jnp.ndim(lhs) - len(lc) - len(lb) >= 1) and (jnp.ndim(rhs) - len(rc) - len(rb) >= 1)


@contextlib.contextmanager
def emulated_tf32(scope: str = "gemm"):
    """Trace float32 products at DEFAULT precision as XLA:GPU's TF32 (see the module docstring).

    Args:
      scope: ``"gemm"`` (matrix-matrix products only) or ``"all"``.

    Raises:
      ValueError: for an unknown scope.
    """
    if scope not in SCOPES:
        raise ValueError(f"scope must be one of {SCOPES}, got {scope!r}")

    def dot_general(lhs, rhs, dimension_numbers, precision=None, preferred_element_type=None,
                    **kw):
        if (_is_default(precision) and jnp.result_type(lhs) == jnp.float32
                and jnp.result_type(rhs) == jnp.float32
                and (scope == "all" or _is_gemm(lhs, rhs, dimension_numbers))):
            lhs, rhs = round_tf32(lhs), round_tf32(rhs)
        return _EXACT_DOT_GENERAL(lhs, rhs, dimension_numbers, precision=precision,
                                  preferred_element_type=preferred_element_type, **kw)

    jax.clear_caches()
    _lax_internal.dot_general = dot_general
    try:
        yield
    finally:
        _lax_internal.dot_general = _EXACT_DOT_GENERAL
        jax.clear_caches()
