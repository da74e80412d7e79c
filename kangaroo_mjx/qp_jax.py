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
Jacobi scaling of the variables (unit Hessian diagonal). The pieces, in the order a solve runs
them:

1. ``_problem``: static checks (shapes, options) and dtype; ``_input_status``: the value checks
   (finite data, consistent bounds, convexity, structure) as a status, since values may be
   traced;
2. ``_jacobi_scale``: ``x = D x~`` with a unit diagonal of the scaled Hessian, undone on output;
3. ``_Inequalities``: the operators ``C x``, ``C' v`` and ``|C|' |v|`` over the live rows
   (``C`` itself is never formed);
4. ``_starting_point``: ``start="bounds"``, ``x`` inside the finite bounds with unit slacks
   and duals, or ``start="lsq"``, the least-squares point of one Newton system with unit
   weights, slacks and duals shifted into the positive orthant (below);
5. ``_convergence``: residuals measured against the magnitudes of their summed terms (``|Cx|``,
   ``|s|``, ``|d|``; ``|H||x|``, ``|C'||z|``, ``|g|``), so that float32 can meet the
   tolerances above its rounding floor. The mean complementarity must reach ``eps_abs`` (an
   absolute test: on the WBC's captured states in float64 it meets the 1e-5 relative error
   against PIQP of tests/test_wbc_jax.py; on QPs with multipliers of 1e4 and more it asks for
   slacks that the Newton solves can no longer resolve, where ``keep_best`` helps, below);
6. one KKT factory per Newton mode (``qp_kkt``: dense, or structured by ``dense_head``): each
   returns the Newton solve of one iteration and its residual for one step of refinement;
7. ``_mehrotra_step``: predictor, centring, corrector and the step to the boundary.

A lane whose residuals meet the tolerances is frozen (it takes zero steps from then on), which
keeps it away from the tiny slacks that would otherwise produce NaNs. With ``keep_best=True``
a lane that ends unsolved returns, instead of its last iterate, the one whose largest residual
over its tolerance (primal, equality, dual, gap) was smallest: near a degenerate solution the
iterates can come close and then break down (float32 Newton solves with weights ``z / s``
spread over more than 1e16), and the last iterate may then be far worse than an earlier one.
A converged lane returns its converged iterate either way (bit for bit). ``loop`` chooses how the
iterations run: ``"while"`` (the default) is a ``lax.while_loop`` that stops once every lane is
frozen or ``max_iter`` is reached, so under ``vmap`` it runs as long as the slowest lane;
``"fixed"`` always runs ``max_iter`` iterations (``lax.fori_loop`` with a static trip count),
which gives the same solution on every lane and spares the per-iteration stop test (XLA:GPU
copies a while loop's condition to the host every iteration unless the trip count is known).
Each iteration factorises the ``n x n`` Newton matrix (``qp_linalg.chol_inv``: unrolled for
``n <= unroll_max_n``, LAPACK / cuSOLVER above), handles equality rows through a ``p x p``
Schur complement, and solves twice (predictor, corrector). ``reg`` adds a small primal
regularisation to the Newton matrix only; the residuals, and hence the fixed point, are exact.
The centring target never drops below ``eps_abs / 100``, which keeps ``z / s`` bounded on
degenerate problems.

Polishing (``polish=P``, OSQP's polish made an active-set iteration): on a lane that the
interior point leaves unsolved, P passes guess the active rows (``z > s`` of the returned
iterate), solve the QP with those rows as equalities, and update the guess (drop an active row
whose multiplier has the wrong sign, add a row the solution violates). Each pass factorises
once, with the active rows' weight ``POLISH_WEIGHT`` as their regularisation (bounds: through
the diagonal; general rows: as ``1 / weight`` in the Schur complement, their right-hand side
entering it, so that no weighted residual of magnitude ``weight`` is formed), and takes
``POLISH_SOLVES`` Newton steps of the exact active-set KKT system from the current point
(iterative refinement: the residuals are the unregularised system's). A pass's point is
scored by ``_active_set_merit`` (primal violation, the active rows' slack, equality and dual
residuals, each over ``_convergence``'s tolerance); the lane takes the best pass only where
that is <= 1, i.e. where the point solves the QP to the same tolerances, and then reports
``SOLVED``; otherwise it keeps the interior point's iterate and status. A lane the interior
point solved is never touched (bit for bit) and takes no pass, and a lane stops at its first
pass that solves the QP; with ``loop="while"`` the passes end once every lane has stopped
(under ``vmap``, a batch whose QPs all converge pays one test, one with an unsolved lane as
many passes as that lane takes, each about one iteration's cost). On the pushed robot's
unsolved WBC QPs of docs/results/wbc_replay/, 15 iterations and up to 8 passes solve 19 of 19
in float32, where the interior point alone (40 iterations) solves none; the WBC's solver
(``wbc_jax.WBC_SOLVER``) uses them.

Warm start (``solve_qp(..., active0=...)``): a guess of the active inequality rows, for example
the previous tick's ``QPResult.active`` where consecutive QPs are close (the whole-body
controller at 1 kHz). Up to ``warm_passes`` polishing passes (above) run from that guess before
the interior point; a lane whose pass meets the tolerances is solved there (``warm`` true, 0
interior-point iterations), any other lane starts cold as without a guess (the cold starting
point is computed for every lane). The point a warm lane returns is the same kind as a polished
lane's: an exact active-set solution within the solver's tolerances, so its accuracy is that of
a converged solve. Under ``vmap`` the interior point's loop still runs while any lane of the
batch needs it: the saving comes on batches whose every lane the guess solves.

Structured Newton solve (``dense_head=k``): where H is block diagonal, a dense ``k x k`` block
on the first k variables, which carry no finite bounds, and a diagonal on the rest (the
whole-body controller: joint accelerations, then contact-force coefficients), the Newton matrix
is ``K = B + A' W A`` with ``B = blockdiag(H_head + reg I, diagonal)``. ``H_head`` is factorised
once per solve. Each iteration solves the augmented system with ``lam = W A dx``::

    [B  A'  ] [dx ]   [r]        lam = S^-1 A B^-1 r,   S = A B^-1 A' + W^-1   [m x m]
    [A -W^-1] [lam] = [0],       dx  = B^-1 (r - A' lam)

(the Woodbury identity), with the equality rows E under A in the same Schur complement, ``[A; E]
B^-1 [A; E]' + blockdiag(W^-1, reg I)``, so an iteration factorises one ``(m + p) x (m + p)``
matrix instead of ``n x n`` (the WBC: 18 x 18 against 50 x 50). The row products ``A dx`` that
the multiplier steps need are taken as ``W^-1 lam``: formed as ``A dx`` they would carry a
cancellation error that a large w (an active row) amplifies. In float64 the iterates are those
of the dense path until the weights span about 30 orders of magnitude near convergence; past
that the structured step loses accuracy, and a solve that has not met its tolerances by then
can leave the solution (lab/README.md, "The structured Newton solve near convergence"). The
structure is checked at run time (exact zeros of H off the head and off the diagonal, infinite
head bounds) and a mismatch is reported as ``INVALID_STRUCTURE``, never
solved wrongly. On random problems with strongly active two-sided general rows the structured
path is less accurate than the dense one in float32 (tests/test_qp_jax.py checks it in float64;
the WBC's own float32 accuracy is checked in tests/test_wbc_jax.py).

Starting point ``start="lsq"`` (the cold start of CVXOPT's ``coneqp``): one Newton solve with
unit weights ``w = 1`` on every live row gives the ``x`` that minimises ``1/2 x'Hx + g'x +
1/2 ||C x - d||^2`` subject to ``A_eq x = b_eq``; then ``s = d - C x`` and ``z = -s``, and each
of the two is shifted by ``1 + max(-v)`` where it has a non-positive entry, so that both lie
inside the positive orthant. It costs one factorisation and solve (about half an iteration)
and on the whole-body controller's QPs it saves about a third of the iterations
(docs/benchmarks.md). A lane whose least-squares point is not finite starts as ``"bounds"``.

Why interior point: within 10-20 iterations it reaches 1e-6 relative accuracy against PIQP
on problems with condition number 1e4 and active bounds, where projected-gradient methods need
hundreds to thousands of iterations.

Matmul precision: XLA:GPU computes float32 matrix products in TF32 by default on Ampere and
later cards (10-bit mantissa, ~5e-4 relative error), far above the float32 rounding floor the
tolerances are set for. ``matmul_precision`` (default ``"highest"``: full float32) is applied to
every product the solve traces (``jax.default_matmul_precision`` around the trace); on the CPU
all three settings compute the same full-precision products.

Precision: the caller chooses it by the dtype of the arrays. float64 is used for the
cross-checks against PIQP (``jax_enable_x64`` is never flipped here); float32 is the GPU path and
its accuracy is tested at its own tolerance (tests/test_qp_jax.py).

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

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from kangaroo_mjx import qp_linalg
from kangaroo_mjx.qp_kkt import chol as _chol
from kangaroo_mjx.qp_kkt import kkt_factory as _kkt_factory
from kangaroo_mjx.validation import check_bool

LOOPS = ("while", "fixed")
STARTS = ("bounds", "lsq")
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

# polishing (``SolverOptions.polish``): the weight of an active row (its regularisation is
# 1 / weight) in the Jacobi-scaled variables, the refinement solves per pass, the most passes
POLISH_WEIGHT = 1e6
POLISH_SOLVES = 3
POLISH_MAX = 8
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
      active: [2n + 2m] bool the active inequality rows of the returned point (``z > s``),
        in the order of the inequality form: upper bounds, lower bounds, upper sides of the
        general rows, lower sides (a guess for the next, similar QP: ``active0``).
      warm: [] bool the warm start's passes solved the QP (``active0``; False without it).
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
    active: jax.Array
    warm: jax.Array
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


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Static settings of one solve (see ``solve_qp`` for each; validated by ``resolve``).

    Attributes:
      max_iter: iteration bound, a Python int >= 1.
      eps_abs, eps_rel: residual tolerances; None = ``default_tolerances`` of the dtype.
      reg: Newton-matrix regularisation; None = 1e-12 (float64) or 1e-7 (float32).
      loop: ``"while"`` or ``"fixed"``.
      dense_head: None or the size k of H's dense head (structured Newton solve).
      matmul_precision: one of ``MATMUL_PRECISIONS``.
      unroll_max_n: factorisations of size <= this are unrolled (``qp_linalg.chol_inv``).
      chunk_cpu_lapack: factorise vmapped batches in inline-sized chunks on the CPU.
      start: ``"bounds"`` or ``"lsq"`` (the starting point, module docstring).
      refine: one step of iterative refinement after each Newton solve of an iteration.
      keep_best: return the best iterate of an unsolved lane instead of its last.
      polish: active-set polishing passes on a lane the interior point leaves unsolved
        (0: none; module docstring).
      warm_passes: polishing passes from the guess ``active0`` before the interior point
        (used only where ``solve_qp`` is given ``active0``; module docstring).
    """

    max_iter: int = 30
    eps_abs: float | None = None
    eps_rel: float | None = None
    reg: float | None = None
    loop: str = "while"
    dense_head: int | None = None
    matmul_precision: str = "highest"
    unroll_max_n: int = qp_linalg.UNROLL_MAX_N
    chunk_cpu_lapack: bool = True
    start: str = "bounds"
    refine: bool = True
    keep_best: bool = False
    polish: int = 0
    warm_passes: int = 2

    def resolve(self, n: int, dtype) -> SolverOptions:
        """These options with the dtype defaults filled in, checked for ``n`` variables.

        Raises:
          ValueError: naming the option that is out of range.
        """
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) \
                or self.max_iter < 1:
            raise ValueError(f"max_iter must be a Python int >= 1, got {self.max_iter!r}")
        if self.loop not in LOOPS:
            raise ValueError(f"loop must be one of {LOOPS}, got {self.loop!r}")
        k = self.dense_head
        if k is not None and (isinstance(k, bool) or not isinstance(k, int) or not 0 <= k <= n):
            raise ValueError(f"dense_head must be None or an int in [0, {n}], got {k!r}")
        if self.start not in STARTS:
            raise ValueError(f"start must be one of {STARTS}, got {self.start!r}")
        for name in ("refine", "keep_best", "chunk_cpu_lapack"):
            check_bool(name, getattr(self, name))
        check_matmul_precision("matmul_precision", self.matmul_precision)
        if isinstance(self.polish, bool) or not isinstance(self.polish, int) \
                or not 0 <= self.polish <= POLISH_MAX:
            raise ValueError(f"polish must be a Python int in [0, {POLISH_MAX}], got "
                             f"{self.polish!r}")
        if isinstance(self.warm_passes, bool) or not isinstance(self.warm_passes, int) \
                or not 1 <= self.warm_passes <= POLISH_MAX:
            raise ValueError(f"warm_passes must be a Python int in [1, {POLISH_MAX}], got "
                             f"{self.warm_passes!r}")
        if isinstance(self.unroll_max_n, bool) or not isinstance(self.unroll_max_n, int) \
                or self.unroll_max_n < 0:
            raise ValueError(f"unroll_max_n must be an int >= 0, got {self.unroll_max_n!r}")
        d_abs, d_rel = default_tolerances(dtype)
        reg = (1e-12 if dtype == jnp.float64 else 1e-7) if self.reg is None else self.reg
        return dataclasses.replace(
            self, eps_abs=d_abs if self.eps_abs is None else float(self.eps_abs),
            eps_rel=d_rel if self.eps_rel is None else float(self.eps_rel), reg=float(reg))


def solve_box_qp(H, g, lb, ub, **options) -> QPResult:
    """Minimise 1/2 x'Hx + g'x subject to lb <= x <= ub.

    Args:
      H: [n, n] symmetric positive semi-definite Hessian (symmetrised as (H + H') / 2).
      g: [n] linear term.
      lb, ub: [n] bounds; -inf / +inf drop a side.
      **options: ``SolverOptions`` fields, as for ``solve_qp``.

    Returns:
      QPResult with ``x [n]``.
    """
    return solve_qp(H, g, lb, ub, None, None, None, **options)


def solve_qp(H, g, lb, ub, A=None, l=None, u=None, *, A_eq=None, b_eq=None, active0=None,
             **options) -> QPResult:
    """Minimise 1/2 x'Hx + g'x s.t. lb <= x <= ub, l <= A x <= u, A_eq x = b_eq.

    Args:
      H: [n, n] symmetric positive semi-definite Hessian.
      g: [n] linear term.
      lb, ub: [n] bounds (+-inf drops a side).
      A, l, u: [m, n], [m], [m] general rows, or None for none.
      A_eq, b_eq: [p, n], [p] equality rows, or None for none.
      active0: None, or [2n + 2m] bool a guess of the active inequality rows (the order of
        ``QPResult.active``; rows with an infinite side are ignored): the warm start (module
        docstring).
      **options: the fields of ``SolverOptions``:
        ``max_iter`` (static int >= 1, default 30);
        ``eps_abs``, ``eps_rel`` (tolerances, default by dtype);
        ``reg`` (Newton-matrix regularisation, default by dtype);
        ``loop``: ``"while"`` (stop when every lane is done) or ``"fixed"`` (always
        ``max_iter`` iterations);
        ``dense_head``: None (a dense n x n factorisation per iteration) or k in [0, n]: H is
        ``blockdiag(H[:k, :k], diagonal)`` and the first k variables have no finite bounds;
        the Newton systems are then solved through H's head and one (m + p) x (m + p)
        Woodbury correction (checked at run time: status ``INVALID_STRUCTURE``);
        ``matmul_precision``: one of ``MATMUL_PRECISIONS``, the precision of every float32
        matrix product in the solve; ``"default"`` leaves it to the platform (TF32 on recent
        NVIDIA GPUs);
        ``unroll_max_n``, ``chunk_cpu_lapack``: how factorisations run (``qp_linalg``);
        ``start``: ``"bounds"`` (default: x inside the bounds, unit slacks and duals) or
        ``"lsq"`` (the least-squares point of a unit-weight Newton system, shifted; module
        docstring);
        ``refine``: True (default) or False, one step of iterative refinement after each
        Newton solve;
        ``keep_best``: False (default) or True, an unsolved lane returns its best iterate;
        ``polish``: int in [0, ``POLISH_MAX``] (default 0), active-set polishing passes on a
        lane the interior point leaves unsolved;
        ``warm_passes``: int in [1, ``POLISH_MAX``] (default 2), the passes from ``active0``.

    Returns:
      QPResult.

    Raises:
      ValueError: on inconsistent static shapes or an option out of range (values themselves
        are checked by the status, since they may be traced).
      TypeError: for an unknown option.
    """
    opts = SolverOptions(**options)
    prob, opts = _problem(H, g, lb, ub, A, l, u, A_eq, b_eq, opts)
    if active0 is not None:
        n, m = prob.g.shape[0], prob.A.shape[0]
        active0 = jnp.asarray(active0)
        if active0.shape != (2 * n + 2 * m,):
            raise ValueError(f"active0 must have shape ({2 * n + 2 * m},) (2n + 2m rows, n = "
                             f"{n}, m = {m}), got {active0.shape}")
        active0 = active0.astype(bool)
    with jax.default_matmul_precision(opts.matmul_precision):
        return _solve(prob, opts, active0)


@struct.dataclass
class QP:
    """The arrays of one QP ``1/2 x'Hx + g'x``, ``lb <= x <= ub``, ``l <= A x <= u``,
    ``A_eq x = b_eq``, in one dtype (shapes as in the module docstring)."""

    H: jax.Array
    g: jax.Array
    lb: jax.Array
    ub: jax.Array
    A: jax.Array
    l: jax.Array
    u: jax.Array
    A_eq: jax.Array
    b_eq: jax.Array


def _problem(H, g, lb, ub, A, l, u, A_eq, b_eq, opts: SolverOptions
             ) -> tuple[QP, SolverOptions]:
    """Arrays in a common floating dtype, checked for shape, and the resolved options."""
    H = jnp.asarray(H)
    g = jnp.asarray(g)
    dtype = jnp.result_type(H, g, lb, ub)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.float32
    H = H.astype(dtype)
    g = g.astype(dtype)
    n = g.shape[-1]
    opts = opts.resolve(n, dtype)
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
    return QP(H, g, lb, ub, A, l, u, A_eq, b_eq), opts


# ---------------------------------------------------------------------------- input status
def _data_status(prob: QP, k: int | None):
    """(finite data and no NaN bound, consistent bounds, H has the dense_head structure)."""
    H, g, lb, ub, l, u = prob.H, prob.g, prob.lb, prob.ub, prob.l, prob.u
    A, A_eq, b_eq = prob.A, prob.A_eq, prob.b_eq
    n = g.shape[0]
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
    return finite_data, finite_data & no_nan_bounds, consistent, structured


def _input_status(prob_scaled: QP, checks, opts: SolverOptions, tiny):
    """Status before iterating: ``SOLVED`` (0) where the input is valid, else 2-5.

    ``checks`` are ``_data_status``'s flags; convexity is tested here on the scaled Hessian:
    the Cholesky of ``H + 1e-8 max(1, |H|) I`` must have positive pivots.
    """
    _, finite, consistent, structured = checks
    H = prob_scaled.H
    n, k = H.shape[0], opts.dense_head
    delta = 1e-8 * jnp.maximum(1.0, jnp.max(jnp.abs(H)))
    if k is None:
        _, min_piv = _chol(opts, H + delta * jnp.eye(n, dtype=H.dtype), tiny)
    else:  # block diagonal: the head's pivots and the diagonal tail
        _, min_piv = _chol(opts, H[:k, :k] + delta * jnp.eye(k, dtype=H.dtype), tiny)
        min_piv = jnp.minimum(min_piv, jnp.min(jnp.diag(H)[k:] + delta, initial=jnp.inf))
    return jnp.where(
        ~finite, NON_FINITE,
        jnp.where(~consistent, INVALID_BOUNDS,
                  jnp.where(~structured, INVALID_STRUCTURE,
                            jnp.where(~(min_piv > 0.0), NOT_CONVEX, SOLVED))))


def _jacobi_scale(prob: QP, tiny) -> tuple[QP, jax.Array]:
    """``x = Dv x~`` with ``Dv = 1 / sqrt(diag H)`` (clipped to [1e-4, 1e4]; 1 where the
    diagonal is not positive), so that the scaled Hessian has a unit diagonal."""
    dH = jnp.diag(prob.H)
    Dv = jnp.clip(1.0 / jnp.sqrt(jnp.maximum(dH, tiny)), 1e-4, 1e4)
    Dv = jnp.where(dH > 0, Dv, 1.0)
    scaled = prob.replace(H=Dv[:, None] * prob.H * Dv[None, :], g=Dv * prob.g,
                          lb=prob.lb / Dv, ub=prob.ub / Dv, A=prob.A * Dv[None, :],
                          A_eq=prob.A_eq * Dv[None, :])
    return scaled, Dv


def _masked(prob: QP, valid) -> QP:
    """The problem an invalid lane iterates on instead (identity Hessian, zero data), so that
    its arithmetic stays finite; its result is replaced by the status anyway."""
    n = prob.g.shape[0]
    return prob.replace(
        H=jnp.where(valid, prob.H, jnp.eye(n, dtype=prob.H.dtype)),
        g=jnp.where(valid, prob.g, 0.0), A=jnp.where(valid, prob.A, 0.0),
        A_eq=jnp.where(valid, prob.A_eq, 0.0), b_eq=jnp.where(valid, prob.b_eq, 0.0))


# ---------------------------------------------------------------------------- inequalities
class _Inequalities(NamedTuple):
    """The inequality form ``C x <= d`` with ``C = [I; -I; A; -A]`` and ``d = [ub; -lb; u;
    -l]``; rows with an infinite side (or of an invalid lane) are masked (``on`` false) and
    inert. Row blocks: ``[:n]`` upper bounds, ``[n:2n]`` lower bounds, ``[2n:2n+m]`` upper
    rows, ``[2n+m:]`` lower rows."""

    A: jax.Array  # [m, n]
    d: jax.Array  # [2n + 2m], 0 on masked rows
    on: jax.Array  # [2n + 2m] bool
    onf: jax.Array  # [2n + 2m] the mask as floats

    @classmethod
    def build(cls, prob: QP, valid) -> _Inequalities:
        d_raw = jnp.concatenate([prob.ub, -prob.lb, prob.u, -prob.l])
        on = jnp.isfinite(d_raw) & valid
        return cls(A=prob.A, d=jnp.where(on, d_raw, 0.0), on=on, onf=on.astype(d_raw.dtype))

    def C_mul(self, x):
        """C x with masked rows zeroed: [2n + 2m]."""
        Ax = self.A @ x
        return jnp.concatenate([x, -x, Ax, -Ax]) * self.onf

    def C_mul_given(self, x, Ax):
        """C x from x and a given ``A x`` (see ``_structured_kkt``)."""
        return jnp.concatenate([x, -x, Ax, -Ax]) * self.onf

    def CT_mul(self, v):
        """C' v over the live rows: [n]."""
        n, m = self.A.shape[1], self.A.shape[0]
        v = v * self.onf
        return v[:n] - v[n:2 * n] + self.A.T @ (v[2 * n:2 * n + m] - v[2 * n + m:])

    def CT_abs(self, v):
        """|C|' |v| over the live rows: [n]."""
        n, m = self.A.shape[1], self.A.shape[0]
        v = jnp.abs(v) * self.onf
        return v[:n] + v[n:2 * n] + jnp.abs(self.A.T) @ (v[2 * n:2 * n + m] + v[2 * n + m:])

    def weights(self, s, z, reg):
        """The Newton weights ``w = z / s`` on live rows, summed per variable (bounds, plus
        ``reg``) and per general row: (w [2n + 2m], w_vars [n], w_rows [m])."""
        n, m = self.A.shape[1], self.A.shape[0]
        w = jnp.where(self.on, z / s, 0.0)
        return w, w[:n] + w[n:2 * n] + reg, w[2 * n:2 * n + m] + w[2 * n + m:]

    def max_step(self, v, dv):
        """Largest step in (0, 1] that keeps ``v + step dv >= 0`` on the live rows."""
        ratio = jnp.where((dv < 0) & self.on, -v / jnp.where(dv < 0, dv, -1.0), jnp.inf)
        return jnp.minimum(1.0, jnp.min(ratio, initial=jnp.inf))


class _Iterate(NamedTuple):
    """Primal x [n], slacks s and inequality duals z [2n + 2m], equality duals y [p]."""

    x: jax.Array
    s: jax.Array
    z: jax.Array
    y: jax.Array


def _starting_point(prob: QP, ineq: _Inequalities, valid) -> _Iterate:
    """``start="bounds"``: x at the middle of two finite bounds (else the bound nearest 0),
    slacks at least 1 and unit duals on the live rows."""
    dtype = prob.g.dtype
    n, p = prob.g.shape[0], prob.A_eq.shape[0]
    lb_f = jnp.where(jnp.isfinite(prob.lb) & valid, prob.lb, -_BIG)
    ub_f = jnp.where(jnp.isfinite(prob.ub) & valid, prob.ub, _BIG)
    both = jnp.isfinite(prob.lb) & jnp.isfinite(prob.ub)
    x0 = jnp.where(both, 0.5 * (lb_f + ub_f), jnp.clip(jnp.zeros(n, dtype), lb_f, ub_f))
    x0 = jnp.where(valid, x0, 0.0)
    s0 = jnp.where(ineq.on, jnp.maximum(ineq.d - ineq.C_mul(x0), 1.0), 1.0)
    return _Iterate(x0, s0, ineq.onf, jnp.zeros((p,), dtype))


def _lsq_starting_point(prob: QP, ineq: _Inequalities, valid, factory, opts: SolverOptions
                        ) -> _Iterate:
    """``start="lsq"``: x from the Newton system with unit weights on the live rows,
    ``[H + C'C, E'; E, -reg] [x; y] = [-g + C'd; b_eq]``, then ``s = d - C x`` and ``z = -s``,
    each shifted by ``1 + max(-v)`` over the live rows where that is >= 0. A lane whose x is not
    finite takes ``_starting_point``'s iterate."""
    n, m = prob.g.shape[0], prob.A.shape[0]
    on, onf = ineq.on, ineq.onf
    newton = factory(onf[:n] + onf[n:2 * n] + opts.reg, onf[2 * n:2 * n + m] + onf[2 * n + m:])
    x, _, _ = newton.solve(-prob.g + ineq.CT_mul(ineq.d), prob.b_eq)
    ok = valid & jnp.all(jnp.isfinite(x))
    x = jnp.where(ok, x, 0.0)
    s = (ineq.d - ineq.C_mul(x)) * onf

    def shift(v):
        worst = jnp.max(jnp.where(on, -v, -jnp.inf), initial=-jnp.inf)
        return jnp.where(worst >= 0.0, v + 1.0 + worst, v)

    fallback = _starting_point(prob, ineq, valid)
    it = _Iterate(x, jnp.where(on, shift(s), 1.0), jnp.where(on, shift(-s), 0.0),
                  jnp.zeros_like(prob.b_eq))
    return jax.tree.map(lambda a, b: jnp.where(ok, a, b), it, fallback)


# ---------------------------------------------------------------------------- convergence
class _Residuals(NamedTuple):
    """Dual r_d [n], primal r_p [2n + 2m], equality r_e [p] residuals and the mean
    complementarity mu []."""

    r_d: jax.Array
    r_p: jax.Array
    r_e: jax.Array
    mu: jax.Array
    merit: jax.Array | None = None  # with keep_best: the largest residual over its tolerance


def _residuals(prob: QP, ineq: _Inequalities, it: _Iterate) -> _Residuals:
    n_on = jnp.maximum(jnp.sum(ineq.onf), 1.0)
    r_d = prob.H @ it.x + prob.g + ineq.CT_mul(it.z) + prob.A_eq.T @ it.y
    r_p = (ineq.C_mul(it.x) + it.s - ineq.d) * ineq.onf
    r_e = prob.A_eq @ it.x - prob.b_eq
    return _Residuals(r_d, r_p, r_e, jnp.sum(it.s * it.z * ineq.onf) / n_on)


def _tolerances(prob: QP, ineq: _Inequalities, it: _Iterate, Cx, opts: SolverOptions):
    """(primal, equality, dual) tolerances of an iterate: ``eps_abs + eps_rel`` times the
    magnitudes of the summed terms of each residual, so that the tests sit above their
    rounding error; ``Cx`` is ``ineq.C_mul(it.x)``."""
    scale_g = jnp.maximum(1.0, jnp.max(jnp.abs(prob.g), initial=0.0))
    scale_d = jnp.maximum(1.0, jnp.max(jnp.abs(ineq.d), initial=0.0))
    scale_b = jnp.maximum(1.0, jnp.max(jnp.abs(prob.b_eq), initial=0.0))
    scale_dual = jnp.maximum(
        jnp.maximum(scale_g, jnp.max(jnp.abs(prob.H) @ jnp.abs(it.x), initial=0.0)),
        jnp.max(ineq.CT_abs(it.z), initial=0.0))
    scale_p = jnp.maximum(scale_d, jnp.maximum(jnp.max(jnp.abs(Cx), initial=0.0),
                                               jnp.max(jnp.abs(it.s) * ineq.onf, initial=0.0)))
    eps_abs, eps_rel = opts.eps_abs, opts.eps_rel
    return (eps_abs + eps_rel * scale_p, eps_abs + eps_rel * scale_b,
            eps_abs + eps_rel * scale_dual)


def _convergence(prob: QP, ineq: _Inequalities, it: _Iterate, opts: SolverOptions):
    """(converged, primal residual, dual residual, gap, the residuals), the residuals handed to
    the next iteration so that it does not recompute them."""
    res = _residuals(prob, ineq, it)
    Cx = ineq.C_mul(it.x)
    viol = jnp.max(jnp.maximum(Cx - ineq.d, 0.0) * ineq.onf, initial=0.0)
    prim = jnp.maximum(jnp.max(jnp.abs(res.r_p), initial=0.0), viol)
    eq = jnp.max(jnp.abs(res.r_e), initial=0.0)
    dual = jnp.max(jnp.abs(res.r_d), initial=0.0)
    tol_p, tol_b, tol_d = _tolerances(prob, ineq, it, Cx, opts)
    tol_gap = opts.eps_abs
    ok = (prim <= tol_p) & (eq <= tol_b) & (dual <= tol_d) & (res.mu <= tol_gap)
    if opts.keep_best:  # the largest residual over its tolerance (0 once converged)
        merit = jnp.max(jnp.stack([prim / tol_p, eq / tol_b, dual / tol_d, res.mu / tol_gap]))
        res = res._replace(merit=jnp.where(ok, 0.0, jnp.where(jnp.isfinite(merit), merit,
                                                              jnp.inf)))
    return ok, jnp.maximum(viol, eq), dual, res.mu, res


# ---------------------------------------------------------------------------- one iteration
def _mehrotra_step(prob: QP, ineq: _Inequalities, it: _Iterate, res: _Residuals,
                   factory, opts: SolverOptions, tiny, frozen) -> _Iterate:
    """One Mehrotra predictor-corrector step (zero for a ``frozen`` lane or a non-finite
    direction); slacks and duals stay >= tiny on the live rows."""
    x, s, z, y = it
    r_d, r_p, r_e, mu, _ = res
    on, onf = ineq.on, ineq.onf
    w, w_vars, w_rows = ineq.weights(s, z, opts.reg)
    newton = factory(w_vars, w_rows)
    kkt, kkt_residual = newton.solve, newton.residual
    s_inv = jnp.where(on, 1.0 / s, 0.0)
    n_on = jnp.maximum(jnp.sum(onf), 1.0)

    def newton(r_c, refine: bool):
        rhs_x = -r_d - ineq.CT_mul(w * r_p - s_inv * r_c)
        dx, dy, Adx = kkt(rhs_x, -r_e)
        if refine:  # one step of iterative refinement
            ex, ey = kkt_residual(rhs_x, -r_e, dx, dy, Adx)
            cx, cy, cA = kkt(ex, ey)
            dx, dy, Adx = dx + cx, dy + cy, Adx + cA
        Cdx = ineq.C_mul_given(dx, Adx)
        dz = (w * (Cdx + r_p) - s_inv * r_c) * onf
        ds = (-r_p - Cdx) * onf
        return dx, ds, dz, dy

    # predictor (affine scaling)
    dx_a, ds_a, dz_a, _ = newton(s * z * onf, opts.refine)
    a_aff = jnp.minimum(ineq.max_step(s, ds_a), ineq.max_step(z, dz_a))
    mu_aff = jnp.sum((s + a_aff * ds_a) * (z + a_aff * dz_a) * onf) / n_on
    sigma = jnp.clip((mu_aff / jnp.maximum(mu, tiny)) ** 3, 0.0, 1.0)
    # corrector; the centring target never drops below eps_abs / 100 (keeps z / s bounded)
    mu_floor = 1e-2 * opts.eps_abs
    r_c = (s * z + ds_a * dz_a - jnp.maximum(sigma * mu, mu_floor)) * onf
    dx, ds, dz, dy = newton(r_c, opts.refine)
    alpha = 0.99 * jnp.minimum(ineq.max_step(s, ds), ineq.max_step(z, dz))
    alpha = jnp.where(frozen, 0.0, alpha)
    step_ok = jnp.all(jnp.isfinite(dx)) & jnp.all(jnp.isfinite(dz)) & jnp.all(jnp.isfinite(dy))
    alpha = jnp.where(step_ok, alpha, 0.0)
    return _Iterate(
        x=x + alpha * jnp.where(step_ok, dx, 0.0),
        s=jnp.where(on, jnp.maximum(s + alpha * jnp.where(step_ok, ds, 0.0), tiny), 1.0),
        z=jnp.where(on, jnp.maximum(z + alpha * jnp.where(step_ok, dz, 0.0), tiny), 0.0),
        y=y + alpha * jnp.where(step_ok, dy, 0.0))


# ---------------------------------------------------------------------------- polishing
def _active_set_merit(prob: QP, ineq: _Inequalities, it: _Iterate, act, slack,
                      opts: SolverOptions):
    """The largest residual of an active-set point over its tolerance (``_tolerances``, as in
    ``_convergence``): primal violation, the active rows' slack (their complementarity), the
    equality and the dual residual (a multiplier of the wrong sign, clipped to 0, shows
    there). <= 1: the point solves the QP."""
    res = _residuals(prob, ineq, it)
    tol_p, tol_b, tol_d = _tolerances(prob, ineq, it, ineq.C_mul(it.x), opts)
    prim = jnp.max(jnp.where(ineq.on & ~act, jnp.maximum(-slack, 0.0), 0.0), initial=0.0)
    comp = jnp.max(jnp.where(act, jnp.abs(slack), 0.0), initial=0.0)
    merit = jnp.max(jnp.stack([jnp.maximum(prim, comp) / tol_p,
                               jnp.max(jnp.abs(res.r_e), initial=0.0) / tol_b,
                               jnp.max(jnp.abs(res.r_d), initial=0.0) / tol_d]))
    return jnp.where(jnp.isfinite(merit), merit, jnp.inf)


def _polish(prob: QP, ineq: _Inequalities, it: _Iterate, factory, opts: SolverOptions,
            skip) -> tuple[_Iterate, jax.Array]:
    """Active-set polishing of an iterate (module docstring), at most ``opts.polish`` passes.

    A lane stops after its first pass that meets the tolerances, and a lane with ``skip`` ([]
    bool: the interior point solved it, or its data are invalid) takes none; a stopped lane's
    carry is kept as it is, so ``loop="while"`` (which ends once every lane has stopped) and
    ``"fixed"`` give the same result.

    Returns:
      (the pass of the smallest ``_active_set_merit`` so far as an iterate, or ``it`` itself
      if no pass is finite; whether that pass meets the tolerances).
    """
    n, m = prob.g.shape[0], prob.A.shape[0]
    on, dtype = ineq.on, prob.g.dtype
    up, lo = slice(2 * n, 2 * n + m), slice(2 * n + m, None)

    def one_pass(carry):
        k, stop, state = carry
        act, lam, x, y, best, best_ok, best_merit = state
        lam = jnp.where(act, lam, 0.0)  # a row just added starts at 0, a dropped one leaves
        w = jnp.where(act, POLISH_WEIGHT, 0.0)
        newton = factory(w[:n] + w[n:2 * n] + opts.reg, w[up] + w[lo])
        for _ in range(POLISH_SOLVES):  # static: refinement with the same factors
            # Newton step of the KKT system with the active rows as equalities: the bound rows
            # eliminated through their weight, the general rows' multipliers kept (their
            # right-hand side enters the Schur complement, not a weighted rhs)
            r_x = -(prob.H @ x + prob.g + ineq.CT_mul(lam) + prob.A_eq.T @ y)
            r_c = jnp.where(act, ineq.d - ineq.C_mul(x), 0.0)
            wr_b = (w * r_c).at[2 * n:].set(0.0)
            dx, dy, lam_A = newton.solve_rows(r_x + ineq.CT_mul(wr_b), prob.b_eq - prob.A_eq @ x,
                                              r_c[up] - r_c[lo])
            dlam_b = w[:2 * n] * (ineq.C_mul(dx)[:2 * n] - r_c[:2 * n])
            dlam = jnp.concatenate([dlam_b, lam_A, -lam_A])
            lam = lam + jnp.where(act, dlam, 0.0)
            x, y = x + dx, y + dy
        slack = (ineq.d - ineq.C_mul(x)) * ineq.onf
        cand = _Iterate(x, jnp.where(on & ~act, jnp.maximum(slack, 0.0), jnp.where(on, 0.0, 1.0)),
                        jnp.where(act, jnp.maximum(lam, 0.0), 0.0), y)
        merit = _active_set_merit(prob, ineq, cand, act, slack, opts)
        better = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(y)) & (merit < best_merit)
        best = jax.tree.map(lambda a, b: jnp.where(better, a, b), cand, best)
        # the next active set: the active rows whose multiplier has the right sign, and the
        # rows the point violates
        tol = opts.eps_abs + opts.eps_rel * jnp.abs(ineq.d)
        act = on & ((act & (lam > 0.0)) | (~act & (slack < -tol)))
        new = (act, lam, x, y, best, jnp.where(better, merit <= 1.0, best_ok),
               jnp.where(better, merit, best_merit))
        state = jax.tree.map(lambda a, b: jnp.where(stop, b, a), new, state)
        return k + 1, stop | state[5], state

    act0 = on & (it.z > it.s)
    init = (jnp.zeros((), jnp.int32), jnp.asarray(skip, bool),
            (act0, jnp.where(act0, it.z, 0.0), it.x, it.y, it, jnp.zeros((), bool),
             jnp.asarray(jnp.inf, dtype)))
    if opts.loop == "while":
        _, _, state = jax.lax.while_loop(lambda c: ~c[1] & (c[0] < opts.polish), one_pass, init)
    else:
        _, _, state = jax.lax.fori_loop(0, opts.polish, lambda _, c: one_pass(c), init)
    return state[4], state[5]


# ---------------------------------------------------------------------------- the solve
def _solve(prob: QP, opts: SolverOptions, active0=None) -> QPResult:
    dtype = prob.g.dtype
    n, m = prob.g.shape[0], prob.A.shape[0]
    tiny = jnp.finfo(dtype).tiny ** 0.5
    prob = prob.replace(H=0.5 * (prob.H + prob.H.T))
    checks = _data_status(prob, opts.dense_head)
    prob = prob.replace(H=jnp.where(checks[0], prob.H, jnp.eye(n, dtype=dtype)))
    prob, Dv = _jacobi_scale(prob, tiny)
    pre_status = _input_status(prob, checks, opts, tiny)
    valid = pre_status == SOLVED
    prob = _masked(prob, valid)
    ineq = _Inequalities.build(prob, valid)
    factory = _kkt_factory(prob, opts, tiny)

    def body(carry):
        it, done, iters, res, best = carry
        it_n = _mehrotra_step(prob, ineq, it, res, factory, opts, tiny, done)
        conv_n, _, _, _, res_n = _convergence(prob, ineq, it_n, opts)
        iters_n = iters + jnp.where(done, 0, 1).astype(jnp.int32)
        if opts.keep_best:  # the iterate of the smallest merit so far
            better = (res_n.merit < best[1]) | conv_n
            best = (jax.tree.map(lambda a, b: jnp.where(better, a, b), it_n, best[0]),
                    jnp.where(better, res_n.merit, best[1]))
        return it_n, done | conv_n | ~valid, iters_n, res_n, best

    if opts.start == "lsq":
        it0 = _lsq_starting_point(prob, ineq, valid, factory, opts)
    else:
        it0 = _starting_point(prob, ineq, valid)
    conv0, _, _, _, res0 = _convergence(prob, ineq, it0, opts)
    warm = jnp.zeros((), bool)
    if active0 is not None:  # passes from the guess; a lane they solve starts converged
        act = active0 & ineq.on
        p = prob.A_eq.shape[0]
        it_g = _Iterate(jnp.zeros((n,), dtype), jnp.where(act, 0.0, 1.0).astype(dtype),
                        act.astype(dtype), jnp.zeros((p,), dtype))
        it_w, ok_w = _polish(prob, ineq, it_g, factory,
                             dataclasses.replace(opts, polish=opts.warm_passes), ~valid)
        conv_w, _, _, _, res_w = _convergence(prob, ineq, it_w, opts)
        warm = valid & ok_w & conv_w
        it0, conv0, res0 = jax.tree.map(lambda a, b: jnp.where(warm, a, b),
                                        (it_w, conv_w, res_w), (it0, conv0, res0))
    best0 = (it0, res0.merit) if opts.keep_best else None
    carry = (it0, conv0 | ~valid, jnp.zeros((), jnp.int32), res0, best0)
    if opts.loop == "while":
        it, done, iters, _, best = jax.lax.while_loop(
            lambda c: ~c[1] & (c[2] < opts.max_iter), body, carry)
    else:
        it, done, iters, _, best = jax.lax.fori_loop(0, opts.max_iter, lambda _, c: body(c),
                                                     carry)
    if opts.keep_best:  # a converged lane's best iterate is its converged one
        it = best[0]
    if opts.polish:  # an unsolved lane takes the polished point where that solves the QP
        # done: converged, or invalid data (a frozen lane's iterate stays the converged one)
        it_p, ok_p = _polish(prob, ineq, it, factory, opts, done)
        take = ~done & ok_p
        it = jax.tree.map(lambda a, b: jnp.where(take, a, b), it_p, it)
    conv, prim, dual, gap, _ = _convergence(prob, ineq, it, opts)
    status = jnp.where(valid, jnp.where(conv, SOLVED, MAX_ITER_REACHED), pre_status)
    status = status.astype(jnp.int32)
    x_out = jnp.where(valid, Dv * it.x, jnp.full((n,), jnp.nan, dtype))
    z = it.z.at[:n].divide(Dv).at[n:2 * n].divide(Dv)
    return QPResult(x=x_out, z_bounds=z[:n] - z[n:2 * n],
                    z_rows=z[2 * n:2 * n + m] - z[2 * n + m:], y_eq=it.y, status=status,
                    converged=status == SOLVED, iterations=iters,
                    active=ineq.on & (it.z > it.s), warm=warm, primal_residual=prim,
                    dual_residual=dual, gap=gap)
