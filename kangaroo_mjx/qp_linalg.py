"""Small dense SPD factorisations for the QP solver (``qp_jax``), safe under ``vmap`` on the CPU.

``chol_inv(A, tiny, unroll_max_n=..., chunk_cpu_lapack=...)`` returns the inverse Cholesky
factor ``Linv = L^-1`` of ``A = L L'`` and the smallest pivot, so that ``A^-1 b = Linv' (Linv
b)`` (``inv_apply``) is two mat-vecs. Two implementations:

- **unrolled** (``n <= unroll_max_n``): a right-looking factorisation and a forward
  substitution, unrolled over the static n with whole-row/column array ops (2n fused steps,
  the same code in every lane under vmap). A non-positive pivot is clamped to ``tiny``.
- **LAPACK / cuSOLVER** (larger n): ``jnp.linalg.cholesky`` and ``solve_triangular``. A failed
  factorisation is replaced by the identity and reported as a pivot of ``-inf``.

Either way the result stays finite and the caller's status reports a non-positive pivot.

Batches on the CPU: jaxlib 0.10's CPU LAPACK kernels split a batched call into chunks on XLA's
intra-op thread pool and wait for them from inside that pool, once ``batch * n^3 / 3 >= 200
000``; two such calls at once (the planner's and the WBC's factorisations in one controller
tick) can occupy every worker and hang for good (``cpu_batch``; reproduced in
tests/test_cpu_batch.py). With ``chunk_cpu_lapack`` (the default), the LAPACK branch carries a
batching rule that folds every enclosing ``vmap`` into one explicit batch and, on the CPU,
factorises it in chunks below the split size, one after another (``lax.map``); other platforms
keep the single batched call (cuSOLVER on the GPU). ``chunk_cpu_lapack=False`` keeps the plain
batched call everywhere (for benchmarks that compare the two).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import jax.scipy.linalg

from kangaroo_mjx.cpu_batch import lapack_inline_max, map_in_groups

# default largest n factorised by the unrolled form (see docs/benchmarks.md for the timings
# behind it)
UNROLL_MAX_N = 8


def inv_apply(Linv, b):
    """``(L L')^-1 b`` from the inverse factor ``Linv [n, n]``; ``b`` is [n] or [n, r]."""
    return Linv.T @ (Linv @ b)


def chol_inv(A, tiny, *, unroll_max_n: int = UNROLL_MAX_N, chunk_cpu_lapack: bool = True):
    """Inverse Cholesky factor of a small SPD matrix.

    Args:
      A: [n, n] symmetric matrix (positive definite for a meaningful factor).
      tiny: [] floor for the pivots of the unrolled form.
      unroll_max_n: static; the unrolled form is used for ``n <= unroll_max_n``.
      chunk_cpu_lapack: static; factorise vmapped batches in inline-sized chunks on the CPU
        (see the module docstring).

    Returns:
      (Linv [n, n], smallest pivot ``L_kk^2`` []); a non-positive pivot shows there (as -inf
      on the LAPACK path).
    """
    n = A.shape[-1]
    if n > unroll_max_n:
        return _lapack_chol_inv(bool(chunk_cpu_lapack))(A)
    return _unrolled_chol_inv(A, tiny)


def _unrolled_chol_inv(A, tiny):
    n = A.shape[-1]
    eye = jnp.eye(n, dtype=A.dtype)
    L = jnp.zeros_like(A)
    minp = jnp.asarray(jnp.inf, A.dtype)
    rows = jnp.arange(n)
    for k in range(n):
        piv = A[k, k]
        minp = jnp.minimum(minp, piv)
        d = jnp.sqrt(jnp.maximum(piv, tiny))
        col = jnp.where(rows >= k, A[:, k] / d, 0.0)
        L = L.at[:, k].set(col)
        A = A - jnp.outer(col, col)
    X = jnp.zeros_like(A)
    for k in range(n):
        X = X.at[k].set((eye[k] - L[k] @ X) / L[k, k])
    return X, minp


def _lapack_chol_inv_one(A):
    """LAPACK / cuSOLVER inverse factor of one matrix [n, n] (or a batch under vmap)."""
    n = A.shape[-1]
    eye = jnp.eye(n, dtype=A.dtype)
    L = jnp.linalg.cholesky(A)
    ok = jnp.all(jnp.isfinite(L))
    dL = jnp.diag(L)
    minp = jnp.where(ok, jnp.min(dL) ** 2, -jnp.inf).astype(A.dtype)
    L = jnp.where(ok & (jnp.min(dL) > 0), L, eye)
    X = jax.scipy.linalg.solve_triangular(L, eye, lower=True)
    return X, minp


@functools.cache
def _lapack_chol_inv(chunk: bool):
    """``_lapack_chol_inv_one`` with a batching rule that, with ``chunk``, keeps the CPU's
    LAPACK calls inline-sized (one function per setting, built once)."""

    @jax.custom_batching.custom_vmap
    def rows(A):
        # over an explicit batch A [b, n, n]; its own rule folds an outer vmap into that batch,
        # so ``split`` always sees the whole batch the LAPACK kernel would get
        return jax.vmap(_lapack_chol_inv_one)(A)

    @rows.def_vmap
    def _rows_vmap(axis_size, in_batched, A):
        del axis_size
        if not in_batched[0]:
            return rows(A), (False, False)
        o, b = A.shape[:2]
        X, minp = split(A.reshape((o * b,) + A.shape[2:]))
        return (X.reshape(A.shape), minp.reshape((o, b))), (True, True)

    def split(A):
        b, n = A.shape[0], A.shape[-1]
        g = lapack_inline_max(n)
        if not chunk or b <= g:
            return rows(A)
        return jax.lax.platform_dependent(
            A, cpu=lambda A_: map_in_groups(rows, (A_,), g), default=rows)

    @jax.custom_batching.custom_vmap
    def one(A):
        return _lapack_chol_inv_one(A)

    @one.def_vmap
    def _one_vmap(axis_size, in_batched, A):
        del axis_size
        if not in_batched[0]:
            return one(A), (False, False)
        return split(A), (True, True)

    return one
