"""Small dense convex QP solver in JAX, jit- and vmap-able, with a bounded cost under vmap.

Problem (one solver for the planner's box QP and the whole-body controller's QP)::

    minimise    1/2 x' H x + g' x
    subject to  lb <= x <= ub          (bounds; +-inf entries are dropped)
                l  <= A x <= u         (optional general rows; +-inf sides are dropped)
                A_eq x = b_eq          (optional equality rows)

``solve_box_qp`` is the bounds-only entry point, ``solve_qp`` takes the general and equality rows
too; both run the same code. Shapes: ``H [n, n]``, ``g [n]``, ``lb, ub [n]``, ``A [m, n]``,
``l, u [m]``, ``A_eq [p, n]``, ``b_eq [p]``. Leading batch axes are handled with ``jax.vmap``.

Method: Mehrotra predictor-corrector primal-dual interior point on the inequality form ``C x + s
= d, s >= 0`` (the rows of C are +-I for the bounds and +-A for the general rows), after a
Jacobi scaling of the variables (unit Hessian diagonal). A lane whose residuals meet the
tolerances is frozen (it takes zero steps from then on), which keeps it away from the tiny
slacks that would otherwise produce NaNs. ``loop`` chooses how the iterations run: ``"while"``
(the default) is a ``lax.while_loop`` that stops once every lane is frozen or ``max_iter`` is
reached, so under ``vmap`` it runs as long as the slowest lane; ``"fixed"`` always runs
``max_iter`` iterations (``lax.fori_loop`` with a static trip count), which gives the same
solution on every lane and spares the per-iteration stop test (XLA:GPU copies a while loop's
condition to the host and waits for the stream every iteration unless the trip count is known).
Measured on an H100 (docs/benchmarks.md), the walking controller at B = 1024 ran 1.35 times
faster with ``"while"``: the iterations it saves outweigh the host round trips. Each iteration
factorises the ``n x n`` Newton matrix (an unrolled Cholesky in whole-array ops for ``n <=
UNROLL_MAX_N``, LAPACK / cuSOLVER above: see ``_chol_inv``), handles equality rows through a ``p
x p`` Schur complement, and solves twice (predictor, corrector), each solve with one step of
iterative refinement. ``reg`` adds a small primal regularisation to the Newton matrix only; the
residuals, and hence the fixed point, are exact. The centring target never drops below ``eps_abs
/ 100``, which keeps ``z / s`` bounded on degenerate problems. The primal and dual residuals are
measured against the magnitudes of their summed terms (``|Cx|``, ``|s|``, ``|d|``; ``|H||x|``,
``|C'||z|``, ``|g|``), so that float32 can meet them above its rounding floor.

Structured Newton solve (``dense_head=k``): where H is block diagonal, a dense ``k x k`` block
on the first k variables, which carry no finite bounds, and a diagonal on the rest (the
whole-body controller: joint accelerations, then contact-force coefficients), the Newton matrix
is ``K = B + A' W A`` with ``B = blockdiag(H_head + reg I, diagonal)``. ``H_head`` is factorised
once per solve. Each iteration solves the augmented system with ``lam = W A dx``::

    [B  A'  ] [dx ]   [r]        lam = S^-1 A B^-1 r,   S = A B^-1 A' + W^-1   [m x m]
    [A -W^-1] [lam] = [0],       dx  = B^-1 (r - A' lam)

(the Woodbury identity), so an iteration factorises ``m x m`` instead of ``n x n`` (the WBC: 12
torque rows against 50 variables). The row products ``A dx`` that the multiplier steps need are
taken as ``W^-1 lam``: formed as ``A dx`` they would carry a cancellation error that a large w
(an active row) amplifies. ``kkt_form`` chooses how the four solves of an iteration are done:
``"factor"`` applies B^-1 and S^-1 through their factors (fewest flops), ``"map"`` first forms
the whole solution map ``[r; r_eq] -> [dx; lam; dy]`` as one matrix, so each solve is a single
mat-vec (fewer, larger operations, for devices where an iteration costs its number of kernels).
In float64 the iterates are those of the dense path. The structure is checked at run time
(exact zeros of H off the head and off the diagonal, infinite head bounds) and a mismatch is
reported as ``INVALID_STRUCTURE``, never solved wrongly. On random problems with strongly
active two-sided general rows the structured path is less accurate than the dense one in
float32 (tests/test_qp_jax.py checks it in float64; the WBC's own float32 accuracy is checked
in tests/test_wbc_jax.py).

Why interior point: within 10-20 iterations it reaches 1e-6 relative accuracy against PIQP
on problems with condition number 1e4 and active bounds, where projected-gradient methods need
hundreds to thousands of iterations (see ``../shared/docs/NOTES.md``).

Matmul precision: XLA:GPU computes float32 matrix products in TF32 by default on Ampere and
later cards (10-bit mantissa, ~5e-4 relative error), far above the float32 rounding floor the
tolerances are set for. ``matmul_precision`` (default ``"highest"``: full float32) is applied to
every product the solve traces (``jax.default_matmul_precision`` around the trace); on the CPU
all three settings compute the same full-precision products.

Precision: the caller chooses it by the dtype of the arrays. float64 is used for the
cross-checks against PIQP (``jax_enable_x64`` is never flipped here); float32 is the GPU path and
its accuracy is measured and tested at its own tolerance (tests/test_qp_jax.py).

Status (``QPResult.status``): every result carries one, never a silent NaN.

    SOLVED            0  residuals below tolerance
    MAX_ITER_REACHED  1  ran ``max_iter`` iterations without meeting them (e.g. infeasible rows)
    INVALID_BOUNDS    2  some lb > ub or l > u (or an infinite bound on the wrong side)
    NON_FINITE        3  NaN/inf in H, g, A, A_eq, b_eq, or NaN in a bound
    NOT_CONVEX        4  H is indefinite: the Cholesky of the scaled H + 1e-8 max(1, |H|) I
                         meets a non-positive pivot
    INVALID_STRUCTURE 5  ``dense_head`` was given but H or the bounds do not have that structure

For statuses 2-5, ``x`` is filled with NaN *and* flagged by the status, so a caller that checks
``result.converged`` (or ``status == SOLVED``) can fall back; ``x`` is never NaN with status 0.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jax.scipy.linalg
from flax import struct

from kangaroo_mjx.cpu_batch import lapack_inline_max, map_in_groups

LOOPS = ("while", "fixed")
KKT_FORMS = ("factor", "map")
# jax.default_matmul_precision names accepted by ``matmul_precision``
MATMUL_PRECISIONS = ("highest", "high", "default")

SOLVED = 0
MAX_ITER_REACHED = 1
INVALID_BOUNDS = 2
NON_FINITE = 3
NOT_CONVEX = 4
INVALID_STRUCTURE = 5

STATUS_NAMES = {
    SOLVED: "SOLVED",
    MAX_ITER_REACHED: "MAX_ITER_REACHED",
    INVALID_BOUNDS: "INVALID_BOUNDS",
    NON_FINITE: "NON_FINITE",
    NOT_CONVEX: "NOT_CONVEX",
    INVALID_STRUCTURE: "INVALID_STRUCTURE",
}

_BIG = 1e20  # stand-in for masked (infinite) sides: never enters the arithmetic unmasked


@struct.dataclass
class QPResult:
    """Result of one QP solve (add leading batch axes under vmap).

    Attributes:
      x: [n] primal solution (NaN only when status is 2, 3, 4 or 5).
      z_bounds: [n] multiplier of the bounds, positive where ub is active, negative where lb is.
      z_rows: [m] multiplier of the general rows, same sign convention.
      y_eq: [p] multiplier of the equality rows.
      status: [] int32 status code (see module docstring).
      converged: [] bool, status == SOLVED.
      iterations: [] int32 iterations this lane took before it froze (<= max_iter).
      primal_residual: [] max constraint violation (inf-norm), in the Jacobi-scaled variables.
      dual_residual: [] inf-norm of H x + g + C' z + A_eq' y, in the Jacobi-scaled variables.
      gap: [] mean complementarity s' z / m.
    """

    x: jax.Array
    z_bounds: jax.Array
    z_rows: jax.Array
    y_eq: jax.Array
    status: jax.Array
    converged: jax.Array
    iterations: jax.Array
    primal_residual: jax.Array
    dual_residual: jax.Array
    gap: jax.Array


def check_matmul_precision(name: str, value) -> None:
    """Raise ValueError naming ``name`` unless ``value`` is one of ``MATMUL_PRECISIONS``."""
    if value not in MATMUL_PRECISIONS:
        raise ValueError(f"{name} must be one of {MATMUL_PRECISIONS}, got {value!r}")


def default_tolerances(dtype) -> tuple[float, float]:
    """(eps_abs, eps_rel) suited to a dtype: tight for float64, near the float32 plateau else."""
    if jnp.dtype(dtype) == jnp.float64:
        return 1e-10, 1e-10
    return 1e-7, 1e-6


def solve_box_qp(H, g, lb, ub, *, max_iter: int = 30, eps_abs: float | None = None,
                 eps_rel: float | None = None, reg: float | None = None,
                 loop: str = "while", dense_head: int | None = None,
                 kkt_form: str = "factor", matmul_precision: str = "highest") -> QPResult:
    """Minimise 1/2 x'Hx + g'x subject to lb <= x <= ub.

    Args:
      H: [n, n] symmetric positive semi-definite Hessian.
      g: [n] linear term.
      lb, ub: [n] bounds; -inf / +inf drop a side.
      max_iter: iteration bound (static Python int, >= 1).
      eps_abs, eps_rel: residual tolerances; default by dtype (``default_tolerances``).
      reg: Newton-matrix regularisation; default 1e-12 (float64) or 1e-7 (float32).
      loop: ``"while"`` or ``"fixed"`` (see ``solve_qp``).
      dense_head, kkt_form: structured Newton solve (see ``solve_qp``).
      matmul_precision: see ``solve_qp``.
      (The Hessian is symmetrised as (H + H') / 2.)

    Returns:
      QPResult with ``x [n]``.
    """
    n = jnp.shape(g)[-1]
    dtype = jnp.result_type(H, g)
    A = jnp.zeros((0, n), dtype)
    e = jnp.zeros((0,), dtype)
    return solve_qp(H, g, lb, ub, A, e, e, A_eq=None, b_eq=None, max_iter=max_iter,
                    eps_abs=eps_abs, eps_rel=eps_rel, reg=reg, loop=loop,
                    dense_head=dense_head, kkt_form=kkt_form,
                    matmul_precision=matmul_precision)


def solve_qp(H, g, lb, ub, A=None, l=None, u=None, *, A_eq=None, b_eq=None, max_iter: int = 30,
             eps_abs: float | None = None, eps_rel: float | None = None,
             reg: float | None = None, loop: str = "while",
             dense_head: int | None = None, kkt_form: str = "factor",
             matmul_precision: str = "highest") -> QPResult:
    """Minimise 1/2 x'Hx + g'x s.t. lb <= x <= ub, l <= A x <= u, A_eq x = b_eq.

    Args:
      H: [n, n] symmetric positive semi-definite Hessian.
      g: [n] linear term.
      lb, ub: [n] bounds (+-inf drops a side).
      A, l, u: [m, n], [m], [m] general rows, or None for none.
      A_eq, b_eq: [p, n], [p] equality rows, or None for none.
      max_iter: iteration bound (static Python int, >= 1).
      eps_abs, eps_rel: tolerances; default by dtype.
      reg: Newton-matrix regularisation; default by dtype.
      loop: ``"while"`` (stop when every lane is done) or ``"fixed"`` (always ``max_iter``
        iterations); see the module docstring.
      dense_head: None (a dense n x n factorisation per iteration) or k in [0, n]: H is
        ``blockdiag(H[:k, :k], diagonal)`` and the first k variables have no finite bounds; the
        Newton systems are then solved through H's head and an m x m Woodbury correction (see
        the module docstring). Checked at run time (status ``INVALID_STRUCTURE``).
      kkt_form: with ``dense_head``, how each iteration's four Newton solves are done:
        ``"factor"`` (through the factors, fewest flops) or ``"map"`` (the solution map formed
        as one matrix, then one mat-vec per solve: fewer, larger operations).
      matmul_precision: one of ``MATMUL_PRECISIONS``, the precision of every float32 matrix
        product in the solve (see the module docstring); ``"default"`` leaves it to the
        platform (TF32 on recent NVIDIA GPUs).

    Returns:
      QPResult.

    Raises:
      ValueError: on inconsistent static shapes, ``max_iter < 1``, an unknown ``loop``,
        ``kkt_form`` or ``matmul_precision``, or a ``dense_head`` outside [0, n] (values
        themselves are checked by the status, since they may be traced).
    """
    if not isinstance(max_iter, int) or max_iter < 1:
        raise ValueError(f"max_iter must be a Python int >= 1, got {max_iter!r}")
    if loop not in LOOPS:
        raise ValueError(f"loop must be one of {LOOPS}, got {loop!r}")
    H = jnp.asarray(H)
    g = jnp.asarray(g)
    dtype = jnp.result_type(H, g, lb, ub)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.float32
    H = H.astype(dtype)
    g = g.astype(dtype)
    n = g.shape[-1]
    if H.shape != (n, n):
        raise ValueError(f"H must have shape ({n}, {n}) to match g [{n}], got {H.shape}")
    lb = jnp.broadcast_to(jnp.asarray(lb, dtype), (n,))
    ub = jnp.broadcast_to(jnp.asarray(ub, dtype), (n,))
    if A is None:
        A = jnp.zeros((0, n), dtype)
        l = u = jnp.zeros((0,), dtype)
    A = jnp.asarray(A, dtype)
    m = A.shape[0]
    if A.shape != (m, n):
        raise ValueError(f"A must have shape (m, {n}), got {A.shape}")
    l = jnp.broadcast_to(jnp.asarray(l, dtype), (m,))
    u = jnp.broadcast_to(jnp.asarray(u, dtype), (m,))
    if A_eq is None:
        A_eq = jnp.zeros((0, n), dtype)
        b_eq = jnp.zeros((0,), dtype)
    A_eq = jnp.asarray(A_eq, dtype)
    p = A_eq.shape[0]
    if A_eq.shape != (p, n):
        raise ValueError(f"A_eq must have shape (p, {n}), got {A_eq.shape}")
    b_eq = jnp.broadcast_to(jnp.asarray(b_eq, dtype), (p,))
    d_eps_abs, d_eps_rel = default_tolerances(dtype)
    eps_abs = d_eps_abs if eps_abs is None else float(eps_abs)
    eps_rel = d_eps_rel if eps_rel is None else float(eps_rel)
    if reg is None:
        reg = 1e-12 if dtype == jnp.float64 else 1e-7
    if dense_head is not None and (isinstance(dense_head, bool) or not isinstance(
            dense_head, int) or not 0 <= dense_head <= n):
        raise ValueError(f"dense_head must be None or an int in [0, {n}], got {dense_head!r}")
    if kkt_form not in KKT_FORMS:
        raise ValueError(f"kkt_form must be one of {KKT_FORMS}, got {kkt_form!r}")
    check_matmul_precision("matmul_precision", matmul_precision)
    with jax.default_matmul_precision(matmul_precision):
        return _solve(H, g, lb, ub, A, l, u, A_eq, b_eq, max_iter, eps_abs, eps_rel,
                      float(reg), loop, dense_head, kkt_form)


# largest n factorised by the unrolled Cholesky; larger systems use LAPACK / cuSOLVER (measured
# on the 2-core CPU: at n = 50 the unrolled form took 1.30 ms against 0.056 ms for
# jnp.linalg.cholesky + a triangular solve; at n = 7 it was 40 us against 22 us, single calls
# with dispatch included)
UNROLL_MAX_N = 8


# On the CPU, keep every batched LAPACK call small enough to run inline (see
# ``_lapack_chol_inv``); module level so that experiments/bench_ctl_parts.py can time the plain
# batched call against it
CPU_CHUNK_LAPACK = True


def _lapack_chol_inv_one(A):
    """LAPACK / cuSOLVER branch of ``_chol_inv`` for one matrix [n, n] (or a batch under vmap)."""
    n = A.shape[-1]
    eye = jnp.eye(n, dtype=A.dtype)
    L = jnp.linalg.cholesky(A)
    ok = jnp.all(jnp.isfinite(L))
    dL = jnp.diag(L)
    minp = jnp.where(ok, jnp.min(dL) ** 2, -jnp.inf).astype(A.dtype)
    L = jnp.where(ok & (jnp.min(dL) > 0), L, eye)
    X = jax.scipy.linalg.solve_triangular(L, eye, lower=True)
    return X, minp


@jax.custom_batching.custom_vmap
def _lapack_chol_inv_rows(A):
    """``_lapack_chol_inv_one`` over an explicit batch A [b, n, n]: ([b, n, n], [b]).

    Its own batching rule folds an outer vmap into the explicit batch, so that ``_lapack_split``
    always sees the whole batch the LAPACK kernel would get, however many vmaps are nested.
    """
    return jax.vmap(_lapack_chol_inv_one)(A)


@_lapack_chol_inv_rows.def_vmap
def _lapack_chol_inv_rows_vmap(axis_size, in_batched, A):
    if not in_batched[0]:
        return _lapack_chol_inv_rows(A), (False, False)
    o, b = A.shape[:2]
    X, minp = _lapack_split(A.reshape((o * b,) + A.shape[2:]))
    return (X.reshape(A.shape), minp.reshape((o, b))), (True, True)


def _lapack_split(A):
    """``_lapack_chol_inv_rows`` of A [b, n, n], in inline-sized chunks on the CPU."""
    b, n = A.shape[0], A.shape[-1]
    g = lapack_inline_max(n)
    if not CPU_CHUNK_LAPACK or b <= g:
        return _lapack_chol_inv_rows(A)

    def chunked(A):
        return map_in_groups(_lapack_chol_inv_rows, (A,), g)

    return jax.lax.platform_dependent(A, cpu=chunked, default=_lapack_chol_inv_rows)


@jax.custom_batching.custom_vmap
def _lapack_chol_inv(A):
    """``_lapack_chol_inv_one`` whose batching rule keeps the CPU's LAPACK calls inline.

    jaxlib 0.10's CPU LAPACK kernels split a batched call into chunks on XLA's intra-op thread
    pool and wait for them from inside that pool, once ``batch * n^3 / 3 >= 200 000``. When two
    such calls run at once (independent factorisations, e.g. the planner's and the WBC's in one
    controller tick) and the pool has no more threads than calls, every worker waits and the
    program hangs for good: reproduced on the 2-core CPU with three independent batched 50 x 50
    Cholesky factorisations in a vmapped loop at B = 64 (tests/test_cpu_batch.py). jaxlib 0.11
    runs the batch inline. Under vmap the CPU lowering therefore factorises the batch in chunks
    below the split size, one chunk after another (``lax.map``); every other platform keeps the
    single batched call (cuSOLVER on the GPU). Measured on the 2-core CPU, the WBC solve at B =
    32 walking states (no chunking needed there) is as fast as with the plain batched call (see
    docs/benchmarks.md). MJX's own factorisations are kept small by running batches in groups
    (``cpu_batch.group_vmap``).
    """
    return _lapack_chol_inv_one(A)


@_lapack_chol_inv.def_vmap
def _lapack_chol_inv_vmap(axis_size, in_batched, A):
    del axis_size
    if not in_batched[0]:
        return _lapack_chol_inv(A), (False, False)
    return _lapack_split(A), (True, True)


def _chol_inv(A, tiny):
    """Inverse Cholesky factor of a small SPD matrix: (Linv [n, n], smallest pivot []).

    ``A = L L'``, then ``Linv = L^-1``, so that ``A^-1 b = Linv' (Linv b)`` is two mat-vecs.
    For ``n <= UNROLL_MAX_N`` a right-looking factorisation and a forward substitution are
    unrolled over the static n with whole-row/column array ops (2n fused steps, the same code in
    every lane under vmap); above it, ``jnp.linalg.cholesky`` and ``solve_triangular`` (LAPACK
    on the CPU, in chunks small enough to run inline under vmap: see ``_lapack_chol_inv``;
    batched cuSOLVER on the GPU). The smallest pivot ``L_kk^2`` is returned; a pivot <= 0 (A
    not positive definite) shows in it (as -inf on the LAPACK path), and the factor is then
    clamped (unrolled) or replaced by the identity (LAPACK), so the result stays finite and the
    caller's status reports the failure.
    """
    n = A.shape[-1]
    if n > UNROLL_MAX_N:
        return _lapack_chol_inv(A)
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


def _inv_apply(Linv, b):
    """(L L')^-1 b for b [n] or [n, r]."""
    return Linv.T @ (Linv @ b)


def _solve(H, g, lb, ub, A, l, u, A_eq, b_eq, max_iter, eps_abs, eps_rel, reg, loop, k,
           kkt_form):
    dtype = g.dtype
    n, m, p = g.shape[0], A.shape[0], A_eq.shape[0]
    H = 0.5 * (H + H.T)
    tiny = jnp.finfo(dtype).tiny ** 0.5

    # ---- input checks -> status (values may be traced, so no Python branching) ----
    finite_data = (jnp.all(jnp.isfinite(H)) & jnp.all(jnp.isfinite(g)) & jnp.all(jnp.isfinite(A))
                   & jnp.all(jnp.isfinite(A_eq)) & jnp.all(jnp.isfinite(b_eq)))
    no_nan_bounds = ~(jnp.any(jnp.isnan(lb)) | jnp.any(jnp.isnan(ub)) | jnp.any(jnp.isnan(l))
                      | jnp.any(jnp.isnan(u)))
    bad_side = (jnp.any(lb == jnp.inf) | jnp.any(ub == -jnp.inf) | jnp.any(l == jnp.inf)
                | jnp.any(u == -jnp.inf))
    consistent = ~(jnp.any(lb > ub) | jnp.any(l > u) | bad_side)
    if k is None:
        structured = jnp.ones((), bool)
    else:
        # dense_head=k: H = blockdiag(H[:k, :k], diagonal), the head variables unbounded
        off = jnp.ones((n, n), bool).at[:k, :k].set(False) & ~jnp.eye(n, dtype=bool)
        structured = (jnp.all(jnp.where(off, H, 0.0) == 0.0) & jnp.all(lb[:k] == -jnp.inf)
                      & jnp.all(ub[:k] == jnp.inf))
    H = jnp.where(finite_data, H, jnp.eye(n, dtype=dtype))

    # ---- Jacobi scaling x = D x~ (unit Hessian diagonal), undone on output ----
    dH = jnp.diag(H)
    Dv = jnp.clip(1.0 / jnp.sqrt(jnp.maximum(dH, tiny)), 1e-4, 1e4)
    Dv = jnp.where(dH > 0, Dv, 1.0)
    H = Dv[:, None] * H * Dv[None, :]
    g = Dv * g
    lb, ub = lb / Dv, ub / Dv
    A = A * Dv[None, :]
    A_eq = A_eq * Dv[None, :]

    # convexity: Cholesky of H + delta I must have positive pivots
    scale_H = jnp.maximum(1.0, jnp.max(jnp.abs(H)))
    delta = 1e-8 * scale_H
    if k is None:
        _, min_piv = _chol_inv(H + delta * jnp.eye(n, dtype=dtype), tiny)
    else:  # block diagonal: the head's pivots and the diagonal tail
        _, min_piv = _chol_inv(H[:k, :k] + delta * jnp.eye(k, dtype=dtype), tiny)
        min_piv = jnp.minimum(min_piv, jnp.min(jnp.diag(H)[k:] + delta, initial=jnp.inf))
    convex = min_piv > 0.0
    pre_status = jnp.where(
        ~(finite_data & no_nan_bounds), NON_FINITE,
        jnp.where(~consistent, INVALID_BOUNDS,
                  jnp.where(~structured, INVALID_STRUCTURE,
                            jnp.where(~convex, NOT_CONVEX, SOLVED))))
    valid = pre_status == SOLVED

    # ---- inequality form C x <= d; masked rows (infinite sides) are inert ----
    # C = [I; -I; A; -A] is never formed: the bound rows are applied as +-x and their Newton
    # contribution is diagonal
    d_raw = jnp.concatenate([ub, -lb, u, -l])
    on = jnp.isfinite(d_raw) & valid
    onf = on.astype(dtype)
    d = jnp.where(on, d_raw, 0.0)
    A = jnp.where(valid, A, 0.0)

    def C_mul(x):
        """C x with masked rows zeroed: [2n + 2m]."""
        Ax = A @ x
        return jnp.concatenate([x, -x, Ax, -Ax]) * onf

    def CT_mul(v):
        """C' v over the live rows: [n]."""
        v = v * onf
        return v[:n] - v[n:2 * n] + A.T @ (v[2 * n:2 * n + m] - v[2 * n + m:])

    def CT_abs(v):
        """|C|' |v| over the live rows: [n]."""
        v = jnp.abs(v) * onf
        return v[:n] + v[n:2 * n] + jnp.abs(A.T) @ (v[2 * n:2 * n + m] + v[2 * n + m:])
    g_s = jnp.where(valid, g, 0.0)
    H_s = jnp.where(valid, H, jnp.eye(n, dtype=dtype))
    b_s = jnp.where(valid, b_eq, 0.0)
    A_eq_s = jnp.where(valid, A_eq, 0.0)
    n_on = jnp.maximum(jnp.sum(onf), 1.0)

    # starting point: x inside the finite bounds, unit slacks/duals on live rows
    lb_f = jnp.where(jnp.isfinite(lb) & valid, lb, -_BIG)
    ub_f = jnp.where(jnp.isfinite(ub) & valid, ub, _BIG)
    both = jnp.isfinite(lb) & jnp.isfinite(ub)
    x0 = jnp.where(both, 0.5 * (lb_f + ub_f), jnp.clip(jnp.zeros(n, dtype), lb_f, ub_f))
    x0 = jnp.where(valid, x0, 0.0)
    s0 = jnp.where(on, jnp.maximum(d - C_mul(x0), 1.0), 1.0)
    z0 = onf
    y0 = jnp.zeros((p,), dtype)

    scale_g = jnp.maximum(1.0, jnp.max(jnp.abs(g_s), initial=0.0))
    scale_d = jnp.maximum(1.0, jnp.max(jnp.abs(d), initial=0.0))
    scale_b = jnp.maximum(1.0, jnp.max(jnp.abs(b_s), initial=0.0))

    mu_floor = 1e-2 * eps_abs  # centring target never below this: keeps z / s bounded

    def residuals(x, s, z, y):
        r_d = H_s @ x + g_s + CT_mul(z) + A_eq_s.T @ y
        r_p = (C_mul(x) + s - d) * onf
        r_e = A_eq_s @ x - b_s
        mu = jnp.sum(s * z * onf) / n_on
        return r_d, r_p, r_e, mu

    def is_converged(x, s, z, y):
        """(converged, primal residual, dual residual, gap, the residuals (r_d, r_p, r_e,
        mu)), the residuals handed to the next iteration so that it does not recompute them."""
        r_d, r_p, r_e, mu = res = residuals(x, s, z, y)
        viol = jnp.max(jnp.maximum(C_mul(x) - d, 0.0) * onf, initial=0.0)
        prim = jnp.maximum(jnp.max(jnp.abs(r_p), initial=0.0), viol)
        eq = jnp.max(jnp.abs(r_e), initial=0.0)
        dual = jnp.max(jnp.abs(r_d), initial=0.0)
        # magnitudes of the summed terms, so that the test sits above their rounding error
        scale_dual = jnp.maximum(
            jnp.maximum(scale_g, jnp.max(jnp.abs(H_s) @ jnp.abs(x), initial=0.0)),
            jnp.max(CT_abs(z), initial=0.0))
        scale_p = jnp.maximum(scale_d, jnp.maximum(jnp.max(jnp.abs(C_mul(x)), initial=0.0),
                                                   jnp.max(jnp.abs(s) * onf, initial=0.0)))
        ok = ((prim <= eps_abs + eps_rel * scale_p) & (eq <= eps_abs + eps_rel * scale_b)
              & (dual <= eps_abs + eps_rel * scale_dual) & (mu <= eps_abs))
        return ok, jnp.maximum(viol, eq), dual, mu, res

    def max_step(v, dv):
        ratio = jnp.where((dv < 0) & on, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
        return jnp.minimum(1.0, jnp.min(ratio, initial=jnp.inf))

    if k is not None:
        # structured path: the head of B = H + diag(w_vars) is H's head (+ reg), constant over
        # the iterations; its factor and A B_head^-1 A' are computed once
        A_h = A[:, :k]
        L_head, _ = _chol_inv(H_s[:k, :k] + reg * jnp.eye(k, dtype=dtype), tiny)
        P_head = A_h @ _inv_apply(L_head, A_h.T)  # [m, m]
        h_tail = jnp.diag(H_s)[k:]
        if kkt_form == "map":
            Binv_head = L_head.T @ L_head  # [k, k]
            G_head = A_h @ Binv_head  # A_head B_head^-1  [m, k]

    def newton_system(w_vars, w_rows):
        """Solver of the Newton system with K = H + diag(w_vars) + A' diag(w_rows) A and the
        equality rows: ``kkt(rx, ry) -> (dx, dy, A dx)`` for ``[K E'; E -reg] [dx; dy] = [rx;
        ry]``, and ``residual(rx, ry, dx, dy, Adx) -> (ex, ey)`` for iterative refinement.

        Dense: K's Cholesky. Structured (``dense_head``): the augmented rows ``lam = W A dx``,
        ``[B A'; A -W^-1] [dx; lam] = [rx; 0]``, solved through B (block diagonal) and the m x m
        Schur complement ``A B^-1 A' + W^-1`` (Woodbury). There ``A dx`` is returned as
        ``W^-1 lam``, not as the product ``A dx``: on an active row (large w) the product
        carries a cancellation error that w would amplify into the row's multiplier step.
        """
        if k is None:
            K = H_s + jnp.diag(w_vars) + A.T @ (w_rows[:, None] * A)
            L, _ = _chol_inv(K, tiny)
            if p:
                Y = _inv_apply(L, A_eq_s.T)  # K^-1 E'  [n, p]
                Ls, _ = _chol_inv(A_eq_s @ Y + reg * jnp.eye(p, dtype=dtype), tiny)

            def kkt(rx, ry):
                kx = _inv_apply(L, rx)
                if not p:
                    return kx, jnp.zeros((0,), dtype), A @ kx
                dy = _inv_apply(Ls, A_eq_s @ kx - ry)
                dx = kx - Y @ dy
                return dx, dy, A @ dx

            def residual(rx, ry, dx, dy, Adx):
                return (rx - (K @ dx + A_eq_s.T @ dy), ry - (A_eq_s @ dx - reg * dy))
            return kkt, residual

        d_tail = h_tail + w_vars[k:]
        A_t = A[:, k:]
        w_safe = jnp.maximum(w_rows, tiny)
        if kkt_form == "factor":
            # B^-1 and S^-1 applied through their factors: several small mat-vecs per solve
            Lw, _ = _chol_inv(P_head + (A_t / d_tail[None, :]) @ A_t.T + jnp.diag(1.0 / w_safe),
                              tiny)

            def B_inv(r):
                tail = r[k:] / (d_tail if r.ndim == 1 else d_tail[:, None])
                return jnp.concatenate([_inv_apply(L_head, r[:k]), tail], 0)

            def aug(r):
                """[B A'; A -W^-1] [dx; lam] = [r; 0]: (dx, lam); r [n] or [n, q]."""
                br = B_inv(r)
                lam = _inv_apply(Lw, A @ br)
                return br - B_inv(A.T @ lam), lam

            if p:
                Y, lam_Y = aug(A_eq_s.T)  # [n, p], [m, p]
                Ls, _ = _chol_inv(A_eq_s @ Y + reg * jnp.eye(p, dtype=dtype), tiny)

            def kkt(rx, ry):
                kx, lam = aug(rx)
                if p:
                    dy = _inv_apply(Ls, A_eq_s @ kx - ry)
                    kx, lam = kx - Y @ dy, lam - lam_Y @ dy
                else:
                    dy = jnp.zeros((0,), dtype)
                return kx, dy, lam / w_safe
        else:
            # the solution map [rx; ry] -> [dx; lam; dy] as one matrix, one mat-vec per solve
            G_tail = A_t / d_tail[None, :]
            G = jnp.concatenate([G_head, G_tail], 1)  # A B^-1  [m, n]
            Lw, _ = _chol_inv(P_head + G_tail @ A_t.T + jnp.diag(1.0 / w_safe), tiny)
            Lam = Lw.T @ (Lw @ G)  # S^-1 A B^-1: rx -> lam  [m, n]
            Kinv = (jnp.zeros((n, n), dtype).at[:k, :k].set(Binv_head)
                    + jnp.diag(jnp.concatenate([jnp.zeros(k, dtype), 1.0 / d_tail]))
                    - G.T @ Lam)
            if p:
                Y = Kinv @ A_eq_s.T  # K^-1 E'  [n, p]
                Ls, _ = _chol_inv(A_eq_s @ Y + reg * jnp.eye(p, dtype=dtype), tiny)
                Se_inv = Ls.T @ Ls  # [p, p]
                Dyx = Se_inv @ Y.T  # rx -> dy  [p, n]
                LamE = Lam @ A_eq_s.T  # [m, p]
                M = jnp.concatenate([
                    jnp.concatenate([Kinv - Y @ Dyx, Y @ Se_inv], 1),
                    jnp.concatenate([Lam - LamE @ Dyx, LamE @ Se_inv], 1),
                    jnp.concatenate([Dyx, -Se_inv], 1)], 0)  # [n + m + p, n + p]
            else:
                M = jnp.concatenate([Kinv, Lam], 0)

            def kkt(rx, ry):
                sol = M @ jnp.concatenate([rx, ry])
                return sol[:n], sol[n + m:], sol[n:n + m] / w_safe

        def residual(rx, ry, dx, dy, Adx):
            # K dx = H dx + diag(w_vars) dx + A' W (A dx), with W (A dx) = lam
            Kdx = H_s @ dx + w_vars * dx + A.T @ (w_rows * Adx)
            return rx - (Kdx + A_eq_s.T @ dy), ry - (A_eq_s @ dx - reg * dy)
        return kkt, residual

    def body(carry):
        x, s, z, y, done, iters, (r_d, r_p, r_e, mu) = carry
        w = jnp.where(on, z / s, 0.0)
        w_rows = w[2 * n:2 * n + m] + w[2 * n + m:]
        w_vars = w[:n] + w[n:2 * n] + reg
        kkt, kkt_residual = newton_system(w_vars, w_rows)
        s_inv = jnp.where(on, 1.0 / s, 0.0)

        def newton(r_c):
            rhs_x = -r_d - CT_mul(w * r_p - s_inv * r_c)
            dx, dy, Adx = kkt(rhs_x, -r_e)
            # one step of iterative refinement
            ex, ey = kkt_residual(rhs_x, -r_e, dx, dy, Adx)
            cx, cy, cA = kkt(ex, ey)
            dx, dy, Adx = dx + cx, dy + cy, Adx + cA
            Cdx = jnp.concatenate([dx, -dx, Adx, -Adx]) * onf
            dz = (w * (Cdx + r_p) - s_inv * r_c) * onf
            ds = (-r_p - Cdx) * onf
            return dx, ds, dz, dy

        # predictor (affine scaling)
        dx_a, ds_a, dz_a, _ = newton(s * z * onf)
        a_aff = jnp.minimum(max_step(s, ds_a), max_step(z, dz_a))
        mu_aff = jnp.sum((s + a_aff * ds_a) * (z + a_aff * dz_a) * onf) / n_on
        sigma = jnp.clip((mu_aff / jnp.maximum(mu, tiny)) ** 3, 0.0, 1.0)
        # corrector
        r_c = (s * z + ds_a * dz_a - jnp.maximum(sigma * mu, mu_floor)) * onf
        dx, ds, dz, dy = newton(r_c)
        alpha = 0.99 * jnp.minimum(max_step(s, ds), max_step(z, dz))
        alpha = jnp.where(done, 0.0, alpha)
        step_ok = jnp.all(jnp.isfinite(dx)) & jnp.all(jnp.isfinite(dz)) & jnp.all(jnp.isfinite(dy))
        alpha = jnp.where(step_ok, alpha, 0.0)
        x_n = x + alpha * jnp.where(step_ok, dx, 0.0)
        s_n = jnp.where(on, jnp.maximum(s + alpha * jnp.where(step_ok, ds, 0.0), tiny), 1.0)
        z_n = jnp.where(on, jnp.maximum(z + alpha * jnp.where(step_ok, dz, 0.0), tiny), 0.0)
        y_n = y + alpha * jnp.where(step_ok, dy, 0.0)
        conv_n, _, _, _, res_n = is_converged(x_n, s_n, z_n, y_n)
        iters_n = iters + jnp.where(done, 0, 1).astype(jnp.int32)
        return x_n, s_n, z_n, y_n, done | conv_n | ~valid, iters_n, res_n

    def cond(carry):
        return ~carry[4] & (carry[5] < max_iter)

    conv0, _, _, _, res0 = is_converged(x0, s0, z0, y0)
    carry = (x0, s0, z0, y0, conv0 | ~valid, jnp.zeros((), jnp.int32), res0)
    if loop == "while":
        x, s, z, y, _, iters, _res = jax.lax.while_loop(cond, body, carry)
    else:
        x, s, z, y, _, iters, _res = jax.lax.fori_loop(0, max_iter, lambda _, c: body(c),
                                                       carry)
    conv, prim, dual, gap, _ = is_converged(x, s, z, y)
    status = jnp.where(valid, jnp.where(conv, SOLVED, MAX_ITER_REACHED), pre_status)
    status = status.astype(jnp.int32)
    nan = jnp.full((n,), jnp.nan, dtype)
    x_out = jnp.where(valid, Dv * x, nan)
    z = z.at[:n].divide(Dv).at[n:2 * n].divide(Dv)
    z_b = z[:n] - z[n:2 * n]
    z_r = z[2 * n:2 * n + m] - z[2 * n + m:]
    return QPResult(x=x_out, z_bounds=z_b, z_rows=z_r, y_eq=y, status=status,
                    converged=status == SOLVED, iterations=iters, primal_residual=prim,
                    dual_residual=dual, gap=gap)
