"""The Newton (KKT) solves of ``qp_jax``'s interior point, one factory per Newton mode.

Each factory takes the iteration's weights and returns a ``Newton``: ``solve(rx, ry) -> (dx,
dy, A dx)`` solves ``[K E'; E -reg] [dx; dy] = [rx; ry]`` with ``K = H + diag(w_vars) + A'
diag(w_rows) A`` and the equality rows E; ``residual(rx, ry, dx, dy, Adx) -> (ex, ey)`` is its
residual for iterative refinement; ``solve_rows(rx, ry, r_rows) -> (dx, dy, lam)`` solves the
same system with the general rows' multipliers ``lam`` kept and a right-hand side of their
own, ``[K0 A' E'; A -W^-1 0; E 0 -reg] [dx; lam; dy] = [rx; r_rows; ry]`` (``K0 = H +
diag(w_vars)``; with ``r_rows = 0`` it is ``solve``), for the polishing of ``qp_jax``.
``_dense_kkt`` factorises K (n x n) and the equality rows' p x p Schur complement;
``_structured_kkt`` (``dense_head``) solves through H's dense head and one (m + p) x (m + p)
Woodbury Schur complement (``qp_jax``'s module docstring has the algebra).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from kangaroo_mjx import qp_linalg

if TYPE_CHECKING:  # annotations only: qp_jax imports this module
    from kangaroo_mjx.qp_jax import QP, SolverOptions


def chol(opts: SolverOptions, A, tiny):
    """(inverse factor, smallest pivot) of ``A`` with the options' factorisation settings."""
    return qp_linalg.chol_inv(A, tiny, unroll_max_n=opts.unroll_max_n,
                              chunk_cpu_lapack=opts.chunk_cpu_lapack)


def _eq_schur(opts, A_eq, Y, tiny):
    """Inverse factor of the equality rows' Schur complement ``E K^-1 E' + reg I``."""
    p = A_eq.shape[0]
    return chol(opts, A_eq @ Y + opts.reg * jnp.eye(p, dtype=A_eq.dtype), tiny)[0]


class Newton(NamedTuple):
    """The Newton solves of one set of weights (module docstring)."""

    solve: object
    residual: object
    solve_rows: object


def _dense_kkt(prob: QP, opts: SolverOptions, tiny, w_vars, w_rows):
    """Dense Newton solve: the Cholesky factor of K, then the p x p equality Schur complement."""
    H, A, A_eq = prob.H, prob.A, prob.A_eq
    p = A_eq.shape[0]
    K = H + jnp.diag(w_vars) + A.T @ (w_rows[:, None] * A)
    L, _ = chol(opts, K, tiny)
    if p:
        Y = qp_linalg.inv_apply(L, A_eq.T)  # K^-1 E'  [n, p]
        Ls = _eq_schur(opts, A_eq, Y, tiny)

    def kkt(rx, ry):
        kx = qp_linalg.inv_apply(L, rx)
        if not p:
            return kx, jnp.zeros((0,), rx.dtype), A @ kx
        dy = qp_linalg.inv_apply(Ls, A_eq @ kx - ry)
        dx = kx - Y @ dy
        return dx, dy, A @ dx

    def residual(rx, ry, dx, dy, Adx):
        return (rx - (K @ dx + A_eq.T @ dy), ry - (A_eq @ dx - opts.reg * dy))

    def solve_rows(rx, ry, r_rows):  # lam = W (A dx - r_rows) eliminated: K dx = rx + A'W r
        dx, dy, Adx = kkt(rx + A.T @ (w_rows * r_rows), ry)
        return dx, dy, w_rows * (Adx - r_rows)
    return Newton(kkt, residual, solve_rows)


class _Head(NamedTuple):
    """What the structured solve reuses over the iterations: the inverse factor of H's head
    (+ reg) ``L_head [k, k]``, ``P_head = F_h B_head^-1 F_h'`` over the head columns of
    ``F = [A; A_eq]`` [m + p, m + p], and the Hessian's diagonal tail ``h_tail [n - k]``."""

    L_head: jax.Array
    P_head: jax.Array
    h_tail: jax.Array


def _structured_head(prob: QP, opts: SolverOptions, tiny) -> _Head:
    k = opts.dense_head
    F_h = jnp.concatenate([prob.A, prob.A_eq], 0)[:, :k]
    L_head, _ = chol(opts, prob.H[:k, :k] + opts.reg * jnp.eye(k, dtype=prob.H.dtype), tiny)
    return _Head(L_head, F_h @ qp_linalg.inv_apply(L_head, F_h.T), jnp.diag(prob.H)[k:])


def _head_tail_inv(head: _Head, d_tail, r):
    """B^-1 r for B = blockdiag(H's head + reg, diag(d_tail)): through the head's inverse
    factor and the diagonal tail; r [n] or [n, q]."""
    k = head.L_head.shape[0]
    tail = r[k:] / (d_tail if r.ndim == 1 else d_tail[:, None])
    return jnp.concatenate([qp_linalg.inv_apply(head.L_head, r[:k]), tail], 0)


def _structured_kkt(prob: QP, opts: SolverOptions, tiny, head: _Head, w_vars, w_rows):
    """Woodbury solve through the factors of B and of one Schur complement over the general
    and the equality rows together, ``F = [A; A_eq]``::

        S = F B^-1 F' + blockdiag(W^-1, reg I)    [(m + p) x (m + p)]
        nu = [lam; dy] = S^-1 (F B^-1 rx - [0; ry]),   dx = B^-1 (rx - F' nu)

    which is ``[B A' E'; A -W^-1 0; E 0 -reg I] [dx; lam; dy] = [rx; 0; ry]`` (the equality
    rows carry the same ``reg`` as in the dense path): one factorisation per iteration.

    ``A dx`` is returned as ``W^-1 lam``, not as the product ``A dx``: on an active row (large
    w) the product carries a cancellation error that w would amplify into the row's multiplier
    step.
    """
    k, A, A_eq = opts.dense_head, prob.A, prob.A_eq
    m, p = A.shape[0], A_eq.shape[0]
    dtype = prob.g.dtype
    F = jnp.concatenate([A, A_eq], 0)
    d_tail = head.h_tail + w_vars[k:]
    F_t = F[:, k:]
    w_safe = jnp.maximum(w_rows, tiny)
    diag = jnp.concatenate([1.0 / w_safe, jnp.full((p,), opts.reg, dtype)])
    Lw, _ = chol(opts, head.P_head + (F_t / d_tail[None, :]) @ F_t.T + jnp.diag(diag), tiny)

    def solve_rows(rx, ry, r_rows):
        br = _head_tail_inv(head, d_tail, rx)
        nu = qp_linalg.inv_apply(Lw, F @ br - jnp.concatenate([r_rows, ry]))
        return br - _head_tail_inv(head, d_tail, F.T @ nu), nu[m:], nu[:m]

    def kkt(rx, ry):
        dx, dy, lam = solve_rows(rx, ry, jnp.zeros((m,), dtype))
        return dx, dy, lam / w_safe

    def residual(rx, ry, dx, dy, Adx):
        # K dx = H dx + diag(w_vars) dx + A' W (A dx), with W (A dx) = lam from the solve
        Kdx = prob.H @ dx + w_vars * dx + prob.A.T @ (w_rows * Adx)
        return rx - (Kdx + prob.A_eq.T @ dy), ry - (prob.A_eq @ dx - opts.reg * dy)

    return Newton(kkt, residual, solve_rows)


def kkt_factory(prob: QP, opts: SolverOptions, tiny):
    """``factory(w_vars, w_rows) -> Newton`` for the configured Newton mode; the
    structured modes' per-solve work (the head's factor) is done here, once."""
    if opts.dense_head is None:
        return lambda w_vars, w_rows: _dense_kkt(prob, opts, tiny, w_vars, w_rows)
    head = _structured_head(prob, opts, tiny)
    return lambda w_vars, w_rows: _structured_kkt(prob, opts, tiny, head, w_vars, w_rows)
