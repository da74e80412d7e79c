"""PIQP reference solves and random test problems, for cross-checking ``qp_jax``.

PIQP 0.7 is called with keyword arguments only: since 0.6 its inequality rows are two-sided and
the old positional order is accepted silently and mis-assigned (MAX_ITER_REACHED, x = NaN).
Shapes as in ``qp_jax``: ``H [n, n]``, ``g [n]``, ``lb, ub [n]``, ``A [m, n]``, ``A_eq [p, n]``.
"""

import numpy as np
import piqp


def piqp_result(H, g, lb, ub, A=None, l=None, u=None, A_eq=None, b_eq=None, *,
                eps: float | None = 1e-12):
    """Solve with PIQP's dense solver and return its status.

    Args:
      H, g, lb, ub, A, l, u, A_eq, b_eq: the problem (module docstring); sides beyond +-1e19
        (``qp_jax``'s stand-ins for infinite ones) are passed as infinite.
      eps: PIQP's absolute and relative residual and duality-gap tolerances; None: PIQP's
        defaults.

    Returns:
      (status name, e.g. ``"PIQP_SOLVED"``; [n] solution (float64), or None unless solved).
    """
    def arr(a, side=False):
        a = np.array(a, float)  # a float64 copy
        if side:
            a[a > 1e19], a[a < -1e19] = np.inf, -np.inf
        return a

    s = piqp.DenseSolver()
    if eps is not None:
        s.settings.eps_abs = eps
        s.settings.eps_rel = eps
        s.settings.eps_duality_gap_abs = eps
        s.settings.eps_duality_gap_rel = eps
    kw = dict(P=arr(H), c=arr(g), x_l=arr(lb, True), x_u=arr(ub, True))
    if A is not None and len(A):
        kw.update(G=arr(A), h_l=arr(l, True), h_u=arr(u, True))
    if A_eq is not None and len(A_eq):
        kw.update(A=arr(A_eq), b=arr(b_eq))
    s.setup(**kw)
    status = s.solve()
    x = np.array(s.result.x) if status == piqp.PIQP_SOLVED else None
    return str(status).split(".")[-1], x


def piqp_solve(H, g, lb, ub, A=None, l=None, u=None, A_eq=None, b_eq=None):
    """Solve with PIQP's dense solver at 1e-12 tolerances (``piqp_result``).

    Returns:
      [n] solution (float64).

    Raises:
      RuntimeError: if PIQP does not report PIQP_SOLVED.
    """
    status, x = piqp_result(H, g, lb, ub, A, l, u, A_eq, b_eq)
    if x is None:
        raise RuntimeError(f"PIQP did not solve the problem: status {status}")
    return x


def random_qp(rng, n, cond, m=0, p=0):
    """Random convex QP with Hessian condition number ``cond`` whose solution has active bounds.

    Args:
      rng: numpy Generator (the seed makes it reproducible).
      n, m, p: variables, general rows, equality rows.
      cond: condition number of H.

    Returns:
      (H, g, lb, ub, A, l, u, A_eq, b_eq) as float64 numpy arrays.
    """
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    H = Q @ np.diag(np.logspace(0, np.log10(cond), n)) @ Q.T
    g = rng.standard_normal(n) * np.sqrt(cond)
    lb = -rng.uniform(0.1, 1.0, n)
    ub = rng.uniform(0.1, 1.0, n)
    A = rng.standard_normal((m, n))
    l = -rng.uniform(0.1, 1.0, m)
    u = rng.uniform(0.1, 1.0, m)
    A_eq = rng.standard_normal((p, n))
    b_eq = 0.1 * rng.standard_normal(p)
    return H, g, lb, ub, A, l, u, A_eq, b_eq


def rel_err(x, x_ref):
    """||x - x_ref|| / max(1, ||x_ref||)."""
    return float(np.linalg.norm(np.asarray(x) - x_ref) / max(1.0, np.linalg.norm(x_ref)))


def random_structured_qp(rng, k, n_tail, cond, m=0, p=0):
    """Random convex QP of the structure ``qp_jax.solve_qp(..., dense_head=k)`` exploits, shaped
    like the whole-body controller's: k unbounded variables with a dense Hessian block
    (condition number ``cond``), then ``n_tail`` bounded variables with a diagonal Hessian, and
    general and equality rows over all of them.

    Returns:
      (H, g, lb, ub, A, l, u, A_eq, b_eq) as float64 numpy arrays, n = k + n_tail.
    """
    n = k + n_tail
    H, g, lb, ub, A, l, u, A_eq, b_eq = random_qp(rng, n, cond, m, p)
    Q, _ = np.linalg.qr(rng.standard_normal((k, k)))
    H = np.zeros((n, n))
    H[:k, :k] = Q @ np.diag(np.logspace(0, np.log10(cond), k)) @ Q.T
    H[k:, k:] = np.diag(rng.uniform(1e-3, 1.0, n_tail))
    lb[:k], ub[:k] = -np.inf, np.inf
    lb[k:], ub[k:] = 0.0, rng.uniform(0.5, 2.0, n_tail)
    return H, g, lb, ub, A, l, u, A_eq, b_eq
