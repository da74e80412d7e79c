"""qp_jax against PIQP: accuracy per precision, batching, fixed cost, and bad-input statuses."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kangaroo_mjx import qp_jax
from kangaroo_mjx.qp_reference import piqp_solve, random_qp, random_structured_qp, rel_err

SIZES = (5, 17, 40)  # n = 5..40, few shapes so each jitted solver compiles a few times only

box64 = jax.jit(qp_jax.solve_box_qp)
gen64 = jax.jit(lambda H, g, lb, ub, A, l, u, Ae, be: qp_jax.solve_qp(
    H, g, lb, ub, A, l, u, A_eq=Ae, b_eq=be))


@pytest.mark.parametrize("cond", [10.0, 1e2, 1e4])
def test_box_float64_matches_piqp(cond):
    rng = np.random.default_rng(int(cond))
    worst, n_active = 0.0, 0
    for _ in range(12):
        n = int(rng.choice(SIZES))
        H, g, lb, ub, *_ = random_qp(rng, n, cond)
        x_ref = piqp_solve(H, g, lb, ub)
        res = box64(H, g, lb, ub)
        assert int(res.status) == qp_jax.SOLVED
        worst = max(worst, rel_err(res.x, x_ref))
        n_active += int(np.sum(np.isclose(x_ref, lb, atol=1e-7) | np.isclose(x_ref, ub, atol=1e-7)))
    assert n_active > 0  # the problems do exercise active bounds
    assert worst <= 1e-6, worst


@pytest.mark.parametrize("cond", [10.0, 1e4])
def test_general_rows_float64_matches_piqp(cond):
    rng = np.random.default_rng(7 + int(cond))
    for _ in range(8):
        n = int(rng.choice(SIZES))
        H, g, lb, ub, A, l, u, Ae, be = random_qp(rng, n, cond, m=10, p=3)
        x_ref = piqp_solve(H, g, lb, ub, A, l, u, Ae, be)
        res = gen64(H, g, lb, ub, A, l, u, Ae, be)
        assert int(res.status) == qp_jax.SOLVED
        assert rel_err(res.x, x_ref) <= 1e-6
        np.testing.assert_allclose(Ae @ np.asarray(res.x), be, atol=1e-8)


# float32 (eps_abs 1e-7): measured worst relative errors against PIQP over 40 random problems
# per condition number (n in SIZES) were 8.5e-5 (cond 10), 1.0e-4 (cond 1e2) and 3.7e-6
# (cond 1e4), medians ~5e-7 (CPU, jax 0.10.2, 2026-12-14); 1e-3 leaves a margin of ~10x.
@pytest.mark.parametrize("cond,tol", [(10.0, 1e-3), (1e2, 1e-3), (1e4, 1e-3)])
def test_box_float32_tolerance(cond, tol):
    rng = np.random.default_rng(100 + int(cond))
    f32 = jax.jit(qp_jax.solve_box_qp)
    worst = 0.0
    for _ in range(12):
        n = int(rng.choice(SIZES))
        H, g, lb, ub, *_ = random_qp(rng, n, cond)
        x_ref = piqp_solve(H, g, lb, ub)
        args = [jnp.asarray(a, jnp.float32) for a in (H, g, lb, ub)]
        res = f32(*args)
        assert res.x.dtype == jnp.float32
        assert bool(jnp.all(jnp.isfinite(res.x)))
        worst = max(worst, rel_err(res.x, x_ref))
    assert worst <= tol, worst


def test_vmap_equals_loop_and_fixed_cost():
    rng = np.random.default_rng(3)
    n, B = 12, 16
    probs = [random_qp(rng, n, 1e2)[:4] for _ in range(B)]
    Hs, gs, lbs, ubs = (np.stack(p) for p in zip(*probs, strict=True))
    batched = jax.jit(jax.vmap(qp_jax.solve_box_qp))(Hs, gs, lbs, ubs)
    its = np.asarray(batched.iterations)
    for i in range(B):
        single = box64(Hs[i], gs[i], lbs[i], ubs[i])
        np.testing.assert_allclose(batched.x[i], single.x, rtol=0, atol=1e-12)
        # each lane froze at its own iteration count, the one it takes alone
        assert its[i] == int(single.iterations)
    assert np.all(its <= 30)
    assert len(set(its.tolist())) >= 2, its  # the lanes do differ, so freezing is exercised


@pytest.mark.parametrize("loop", ["while", "fixed"])
def test_loop_modes_match_piqp_and_each_other(loop):
    """Both iteration loops reach the PIQP solution; a lane converged under the fixed loop
    is frozen, so it ends where the while loop stops (same iterate, same count)."""
    rng = np.random.default_rng(11)
    n, B = 17, 8
    probs = [random_qp(rng, n, 1e2, m=10, p=3) for _ in range(B)]
    stack = [np.stack(p) for p in zip(*probs, strict=True)]

    def solve(lp):
        return jax.jit(jax.vmap(lambda H, g, lb, ub, A, l, u, Ae, be: qp_jax.solve_qp(
            H, g, lb, ub, A, l, u, A_eq=Ae, b_eq=be, max_iter=40, loop=lp)))(*stack)

    res, ref = solve(loop), solve("while" if loop == "fixed" else "fixed")
    assert np.all(np.asarray(res.status) == qp_jax.SOLVED)
    for i in range(B):
        assert rel_err(res.x[i], piqp_solve(*probs[i])) <= 1e-6
    np.testing.assert_allclose(res.x, ref.x, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res.iterations, ref.iterations)


K_HEAD = 18  # the whole-body controller's shape: 18 free accelerations, 32 bounded generators
STRUCT64 = jax.jit(lambda H, g, lb, ub, A, l, u, Ae, be: qp_jax.solve_qp(
    H, g, lb, ub, A, l, u, A_eq=Ae, b_eq=be, dense_head=K_HEAD))


@pytest.mark.parametrize("cond", [10.0, 1e3, 1e5])
def test_structured_newton_matches_piqp_and_dense(cond):
    """dense_head: the Woodbury Newton solve reaches PIQP's solution and takes the dense
    path's iterations (same iterates up to rounding)."""
    rng = np.random.default_rng(21 + int(cond))
    n_active = 0
    for _ in range(5):
        prob = random_structured_qp(rng, K_HEAD, 32, cond, m=12, p=6)
        x_ref = piqp_solve(*prob)
        res, dense = STRUCT64(*prob), gen64(*prob)
        assert int(res.status) == qp_jax.SOLVED
        assert rel_err(res.x, x_ref) <= 1e-6
        assert abs(int(res.iterations) - int(dense.iterations)) <= 2
        # the multipliers too (they drive the next iterations, and the controller's forces)
        np.testing.assert_allclose(res.z_rows, dense.z_rows, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(res.y_eq, dense.y_eq, rtol=1e-5, atol=1e-6)
        n_active += int(np.sum(np.isclose(x_ref[K_HEAD:], 0.0, atol=1e-7)))
        n_active += int(np.sum(np.isclose(prob[4] @ x_ref, prob[6], atol=1e-7)
                               | np.isclose(prob[4] @ x_ref, prob[5], atol=1e-7)))
    assert n_active > 0


STRUCT64_LSQ = {form: jax.jit(lambda H, g, lb, ub, A, l, u, Ae, be, form=form: qp_jax.solve_qp(
    H, g, lb, ub, A, l, u, A_eq=Ae, b_eq=be, dense_head=form, start="lsq", keep_best=True))
    for form in (None, K_HEAD)}


@pytest.mark.parametrize("cond", [10.0, 1e3, 1e5])
def test_lsq_start_matches_piqp_dense_and_structured(cond):
    """start="lsq": PIQP's solution on the dense and the structured Newton solves, which take
    the same iterations where both meet the tolerances.

    At cond 1e5 the float64 interior point does not meet its 1e-10 tolerances within 30
    iterations on every problem (dense 94, structured 92 of 100: lab/README.md, "The
    structured Newton solve near convergence"), and on which of them depends on the CPU's
    rounding. There the best iterate (``keep_best``) is held to PIQP's solution instead."""
    rng = np.random.default_rng(51 + int(cond))
    n_solved = 0
    for _ in range(5):
        prob = random_structured_qp(rng, K_HEAD, 32, cond, m=12, p=6)
        x_ref = piqp_solve(*prob)
        dense, struct = STRUCT64_LSQ[None](*prob), STRUCT64_LSQ[K_HEAD](*prob)
        solved = [int(res.status) == qp_jax.SOLVED for res in (dense, struct)]
        for res in (dense, struct):
            assert rel_err(res.x, x_ref) <= 1e-6
        if cond < 1e5:
            assert all(solved)
        if all(solved):
            n_solved += 1
            assert abs(int(struct.iterations) - int(dense.iterations)) <= 2
    assert n_solved >= 3


def test_without_refinement_matches_piqp():
    """Without iterative refinement (the WBC's setting): the same PIQP solution in float64 on
    the WBC's structure. The float32 accuracy of the WBC's own QPs is checked in
    tests/test_wbc_jax.py."""
    rng = np.random.default_rng(61)
    solve = jax.jit(lambda *a: qp_jax.solve_qp(*a[:7], A_eq=a[7], b_eq=a[8], dense_head=K_HEAD,
                                               start="lsq", refine=False))
    for _ in range(4):
        prob = random_structured_qp(rng, K_HEAD, 32, 1e3, m=12, p=6)
        x_ref = piqp_solve(*prob)
        res = solve(*prob)
        assert int(res.status) == qp_jax.SOLVED
        assert rel_err(res.x, x_ref) <= 1e-6


def test_lsq_starting_point_is_the_shifted_least_squares_point():
    """_lsq_starting_point against the formula in numpy: [H + C'C + reg I, E'; E, -reg I]
    [x; y] = [-g + C'd; b_eq] over the finite rows, s = d - Cx and z = -s, each shifted by
    1 + max(-v) where it has a non-positive entry."""
    rng = np.random.default_rng(8)
    H, g, lb, ub, A, l, u, Ae, be = random_qp(rng, 9, 1e2, m=4, p=2)
    lb[0], ub[1], l[2] = -np.inf, np.inf, -np.inf  # a dropped side of each kind
    prob, opts = qp_jax._problem(H, g, lb, ub, A, l, u, Ae, be, qp_jax.SolverOptions())
    ineq = qp_jax._Inequalities.build(prob, jnp.asarray(True))
    factory = qp_jax._kkt_factory(prob, opts, 1e-150)
    it = qp_jax._lsq_starting_point(prob, ineq, jnp.asarray(True), factory, opts)
    n = 9
    C = np.concatenate([np.eye(n), -np.eye(n), A, -A])
    d = np.concatenate([ub, -lb, u, -l])
    live = np.isfinite(d)
    C, d = C[live], d[live]
    p = Ae.shape[0]
    K = np.block([[H + C.T @ C + opts.reg * np.eye(n), Ae.T], [Ae, -opts.reg * np.eye(p)]])
    x = np.linalg.solve(K, np.concatenate([-g + C.T @ d, be]))[:n]
    s = d - C @ x
    assert min(s) < 0 and min(-s) < 0  # both shifts are exercised

    def shift(v):
        return v + 1.0 + max(-v) if max(-v) >= 0 else v

    np.testing.assert_allclose(it.x, x, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(it.s)[live], shift(s), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.asarray(it.z)[live], shift(-s), rtol=1e-9, atol=1e-9)
    assert np.all(np.asarray(it.s)[live] > 0) and np.all(np.asarray(it.z)[live] > 0)
    assert np.all(np.asarray(it.z)[~live] == 0)


def test_structured_newton_checks_the_structure():
    rng = np.random.default_rng(4)
    prob = list(random_structured_qp(rng, 5, 7, 10.0, m=3, p=1))
    solve = jax.jit(lambda *a: qp_jax.solve_qp(*a[:7], A_eq=a[7], b_eq=a[8], dense_head=5))
    assert int(solve(*prob).status) == qp_jax.SOLVED
    H = prob[0].copy()
    H[1, 8] = H[8, 1] = 0.1  # a head-tail coupling
    bad = solve(H, *prob[1:])
    assert int(bad.status) == qp_jax.INVALID_STRUCTURE and bool(jnp.all(jnp.isnan(bad.x)))
    H = prob[0].copy()
    H[6, 9] = H[9, 6] = 0.1  # the tail is not diagonal
    assert int(solve(H, *prob[1:]).status) == qp_jax.INVALID_STRUCTURE
    lb = prob[2].copy()
    lb[0] = -1.0  # a bounded head variable
    assert int(solve(prob[0], prob[1], lb, *prob[3:]).status) == qp_jax.INVALID_STRUCTURE
    with pytest.raises(ValueError, match="dense_head must be None or an int in"):
        qp_jax.solve_qp(*prob[:7], A_eq=prob[7], b_eq=prob[8], dense_head=13)


def test_infinite_bounds_and_unconstrained():
    rng = np.random.default_rng(5)
    H, g, lb, ub, *_ = random_qp(rng, 8, 10.0)
    lb[:3] = -np.inf
    ub[5:] = np.inf
    x_ref = piqp_solve(H, g, lb, ub)
    assert rel_err(box64(H, g, lb, ub).x, x_ref) <= 1e-6
    free = box64(H, g, np.full(8, -np.inf), np.full(8, np.inf))
    np.testing.assert_allclose(free.x, np.linalg.solve(H, -g), rtol=1e-8, atol=1e-10)


def test_bad_inputs_give_status_not_silent_nan():
    rng = np.random.default_rng(9)
    H, g, lb, ub, *_ = random_qp(rng, 6, 10.0)
    swapped = box64(H, g, ub, lb)  # lb > ub
    assert int(swapped.status) == qp_jax.INVALID_BOUNDS and not bool(swapped.converged)
    g_nan = g.copy()
    g_nan[2] = np.nan
    r = box64(H, g_nan, lb, ub)
    assert int(r.status) == qp_jax.NON_FINITE
    H_inf = H.copy()
    H_inf[0, 0] = np.inf
    assert int(box64(H_inf, g, lb, ub).status) == qp_jax.NON_FINITE
    H_ind = H - 2.0 * np.max(np.linalg.eigvalsh(H)) * np.eye(6)
    assert int(box64(H_ind, g, lb, ub).status) == qp_jax.NOT_CONVEX
    # an infeasible general row never reports SOLVED
    A = np.ones((1, 6))
    r = gen64(H, g, lb, ub, A, np.array([100.0]), np.array([101.0]), np.zeros((0, 6)),
              np.zeros(0))
    assert int(r.status) == qp_jax.MAX_ITER_REACHED
    # a good solve never carries NaN
    ok = box64(H, g, lb, ub)
    assert int(ok.status) == qp_jax.SOLVED and bool(jnp.all(jnp.isfinite(ok.x)))


def test_static_argument_errors():
    with pytest.raises(ValueError, match="max_iter"):
        qp_jax.solve_box_qp(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2), max_iter=0)
    with pytest.raises(ValueError, match="loop must be one of"):
        qp_jax.solve_box_qp(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2), loop="until")
    with pytest.raises(ValueError, match="H must have shape"):
        qp_jax.solve_box_qp(np.eye(3), np.zeros(2), -np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match="matmul_precision must be one of"):
        qp_jax.solve_box_qp(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2),
                            matmul_precision="tf32")
    with pytest.raises(ValueError, match="refine must be a bool"):
        qp_jax.solve_box_qp(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2), refine="twice")
    with pytest.raises(ValueError, match="start must be one of"):
        qp_jax.solve_box_qp(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2), start="warm")
    for bad in (-1, 9, True, 2.0):
        with pytest.raises(ValueError, match="polish must be a Python int in"):
            qp_jax.solve_box_qp(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2), polish=bad)
    with pytest.raises(ValueError, match="keep_best must be a bool"):
        qp_jax.solve_box_qp(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2), keep_best=1)
    with pytest.raises(TypeError):
        qp_jax.solve_box_qp(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2), scaling="ruiz")


def _piqp_duals(H, g, lb, ub, A, l, u, A_eq, b_eq):
    """PIQP's (x, z_rows = z_u - z_l, y) at 1e-12 tolerances (keyword arguments only)."""
    import piqp

    s = piqp.DenseSolver()
    for k in ("eps_abs", "eps_rel", "eps_duality_gap_abs", "eps_duality_gap_rel"):
        setattr(s.settings, k, 1e-12)
    s.setup(P=H, c=g, A=A_eq, b=b_eq, G=A, h_l=l, h_u=u, x_l=lb, x_u=ub)
    assert s.solve() == piqp.PIQP_SOLVED
    r = s.result
    return np.array(r.x), np.array(r.z_u) - np.array(r.z_l), np.array(r.y)


@pytest.mark.parametrize("dense_head", [None, K_HEAD])
def test_multipliers_match_piqp_on_badly_scaled_rows(dense_head):
    """PIQP's solution and its row and equality multipliers, on the WBC's structure with
    badly scaled rows and columns (the Jacobi scaling of the variables alone)."""
    rng = np.random.default_rng(71)
    solve = jax.jit(lambda *a: qp_jax.solve_qp(*a[:7], A_eq=a[7], b_eq=a[8],
                                               dense_head=dense_head))
    for _ in range(4):
        H, g, lb, ub, A, l, u, Ae, be = random_structured_qp(rng, K_HEAD, 32, 1e3, m=12, p=6)
        # rows and columns of very different sizes, as in the WBC (N against m/s^2)
        r = 10.0 ** rng.uniform(-2, 2, 12)
        c = np.concatenate([np.ones(K_HEAD), 10.0 ** rng.uniform(-2, 1, 32)])
        H, g, A, Ae = c[:, None] * H * c[None, :], c * g, r[:, None] * A * c, Ae * c
        lb, ub, l, u = lb / c, ub / c, l * r, u * r
        x_ref, z_ref, y_ref = _piqp_duals(H, g, lb, ub, A, l, u, Ae, be)
        res = solve(H, g, lb, ub, A, l, u, Ae, be)
        assert int(res.status) == qp_jax.SOLVED
        assert rel_err(res.x, x_ref) <= 1e-6
        tol = 1e-4 * max(1.0, np.abs(z_ref).max(), np.abs(y_ref).max())
        np.testing.assert_allclose(res.z_rows, z_ref, atol=tol)
        np.testing.assert_allclose(res.y_eq, y_ref, atol=tol)


@pytest.mark.parametrize("option", [dict(keep_best=True), dict(polish=3)],
                         ids=("keep_best", "polish"))
def test_unsolved_lane_options_change_no_converged_solve(option):
    """keep_best and polish act on unsolved lanes only: a converged solve returns its iterate
    itself, bit for bit, in as many iterations (what they do on unsolved QPs is checked
    against PIQP below and in tests/test_wbc_replay.py)."""
    rng = np.random.default_rng(81)
    plain = jax.jit(lambda *a: qp_jax.solve_qp(*a[:7], A_eq=a[7], b_eq=a[8]))
    other = jax.jit(lambda *a: qp_jax.solve_qp(*a[:7], A_eq=a[7], b_eq=a[8], **option))
    for _ in range(4):
        prob = random_qp(rng, 17, 1e3, m=6, p=2)
        a, b = plain(*prob), other(*prob)
        assert int(a.status) == int(b.status) == qp_jax.SOLVED
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.z_rows, b.z_rows)
        np.testing.assert_array_equal(a.iterations, b.iterations)


@pytest.mark.parametrize("dense_head,max_iter", [(None, 4), (K_HEAD, 8)])
def test_polish_solves_what_the_interior_point_left_unsolved(dense_head, max_iter):
    """Too few interior-point iterations leave every QP unsolved; the polishing passes then
    reach PIQP's solution on most of them, and a lane they report SOLVED is PIQP's solution."""
    rng = np.random.default_rng(5)
    kw = dict(max_iter=max_iter, start="lsq", dense_head=dense_head)
    plain = jax.jit(lambda *a: qp_jax.solve_qp(*a[:7], A_eq=a[7], b_eq=a[8], **kw))
    polished = jax.jit(lambda *a: qp_jax.solve_qp(*a[:7], A_eq=a[7], b_eq=a[8], polish=4,
                                                  **kw))
    rescued = 0
    for _ in range(8):
        prob = (random_qp(rng, 17, 1e3, m=6, p=2) if dense_head is None
                else random_structured_qp(rng, K_HEAD, 32, 1e3, m=12, p=6))
        a, b = plain(*prob), polished(*prob)
        x_ref = piqp_solve(*prob)
        assert int(a.status) == qp_jax.MAX_ITER_REACHED and rel_err(a.x, x_ref) > 1e-6
        if int(b.status) == qp_jax.SOLVED:
            rescued += 1
            assert rel_err(b.x, x_ref) <= 1e-6
        else:  # not solved: the interior point's iterate, unchanged
            np.testing.assert_array_equal(a.x, b.x)
    assert rescued >= 6, rescued


def test_polish_stops_per_lane_and_the_two_loops_agree():
    """Under vmap, a batch of QPs of which the interior point solves some: the polishing's
    while loop (which ends once every lane has stopped) and its fixed loop give the same
    solutions bit for bit, and the solved lanes are those of the solve without polishing."""
    rng = np.random.default_rng(7)
    probs = [random_qp(rng, 17, c, m=6, p=2) for c in (1e1, 1e2, 1e3, 1e4) * 2]
    batch = [np.stack(a) for a in zip(*probs, strict=True)]

    def run(**opt):
        return jax.jit(jax.vmap(lambda *a: qp_jax.solve_qp(*a[:7], A_eq=a[7], b_eq=a[8],
                                                           start="lsq", **opt)))(*batch)

    # an iteration cap that some of the QPs need more than (they take 8-12 in float64)
    cap = 9
    plain = run(max_iter=cap)
    loop_w, loop_f = run(max_iter=cap, polish=4), run(max_iter=cap, polish=4, loop="fixed")
    ok = np.asarray(plain.status) == qp_jax.SOLVED
    assert 0 < ok.sum() < len(probs), plain.status  # a mixed batch
    np.testing.assert_array_equal(loop_w.x, loop_f.x)
    np.testing.assert_array_equal(loop_w.status, loop_f.status)
    np.testing.assert_array_equal(np.asarray(loop_w.x)[ok], np.asarray(plain.x)[ok])
    assert (np.asarray(loop_w.status) == qp_jax.SOLVED).sum() > ok.sum()


WARM64 = jax.jit(jax.vmap(lambda H, g, lb, ub, A, l, u, Ae, be, act: qp_jax.solve_qp(
    H, g, lb, ub, A, l, u, A_eq=Ae, b_eq=be, active0=act, dense_head=K_HEAD, start="lsq")))
COLD64 = jax.jit(jax.vmap(lambda H, g, lb, ub, A, l, u, Ae, be: qp_jax.solve_qp(
    H, g, lb, ub, A, l, u, A_eq=Ae, b_eq=be, dense_head=K_HEAD, start="lsq")))


def test_warm_start_solves_a_nearby_qp_at_piqps_solution():
    """active0 from the cold solve of a QP: the warm passes solve the same QP and one whose
    linear term has moved (the next tick's, in the WBC) without an interior-point iteration,
    at PIQP's solution; under vmap the lanes given a wrong guess (none active) start cold and
    reach PIQP's solution in the cold solve's iterations."""
    rng = np.random.default_rng(91)
    probs = [random_structured_qp(rng, K_HEAD, 32, c, m=12, p=6) for c in (10.0, 1e3) * 3]
    batch = [np.stack(a) for a in zip(*probs, strict=True)]
    cold = COLD64(*batch)
    assert np.all(np.asarray(cold.status) == qp_jax.SOLVED)
    act = np.asarray(cold.active)
    assert act.shape == (6, 2 * (K_HEAD + 32) + 2 * 12) and act.sum() > 0
    moved = list(batch)
    moved[1] = batch[1] + 1e-4 * rng.standard_normal(batch[1].shape) * np.abs(batch[1]).max()
    guess = act.copy()
    guess[3:] = False  # lanes 3-5: a wrong guess
    for data, name in ((batch, "same"), (moved, "moved")):
        res = WARM64(*data, guess)
        warm = np.asarray(res.warm)
        assert warm[:3].all() and not warm[3:].any(), (name, warm)
        np.testing.assert_array_equal(np.asarray(res.iterations)[:3], 0)
        assert np.all(np.asarray(res.status) == qp_jax.SOLVED), name
        for k in range(6):
            x_ref = piqp_solve(*(d[k] for d in data))
            assert rel_err(res.x[k], x_ref) <= 1e-6, (name, k)
    np.testing.assert_array_equal(np.asarray(WARM64(*batch, guess).iterations)[3:],
                                  np.asarray(cold.iterations)[3:])


def test_warm_start_argument_errors():
    H, g, lb, ub = np.eye(2), np.zeros(2), -np.ones(2), np.ones(2)
    with pytest.raises(ValueError, match=r"active0 must have shape \(4,\)"):
        qp_jax.solve_box_qp(H, g, lb, ub, active0=np.zeros(3, bool))
    with pytest.raises(ValueError, match="warm_passes must be a Python int in"):
        qp_jax.solve_box_qp(H, g, lb, ub, warm_passes=0)
    res = qp_jax.solve_box_qp(H, np.array([3.0, 0.0]), lb, ub,
                              active0=np.array([False, False, True, False]))
    # x0 = -1 (lower bound active): C row n + 0 of [I; -I]; the guess holds and solves it
    assert bool(res.warm) and int(res.iterations) == 0
    np.testing.assert_allclose(res.x, [-1.0, 0.0], atol=1e-6)


def _dot_precisions(jaxpr):
    """The precision parameter of every dot_general in a jaxpr, nested jaxprs included."""
    out = []
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "dot_general":
            out.append(eqn.params["precision"])
        for v in eqn.params.values():
            for sub in v if isinstance(v, (tuple, list)) else (v,):
                sub = getattr(sub, "jaxpr", sub)  # ClosedJaxpr -> Jaxpr
                if hasattr(sub, "eqns"):
                    out += _dot_precisions(sub)
    return out


@pytest.mark.parametrize("dense_head", [None, 2])
def test_matmul_precision_reaches_every_product(dense_head):
    """GPUs run float32 products in TF32 unless told otherwise (the WBC QP does not converge
    with it: docs/benchmarks.md): the solve's products, inside its loop too, carry the
    requested precision."""
    rng = np.random.default_rng(3)
    n, m = 5, 3
    H = np.diag(rng.uniform(1.0, 2.0, n)).astype(np.float32)
    H[:2, :2] += 0.3
    A = rng.standard_normal((m, n)).astype(np.float32)
    lb = np.r_[-np.inf, -np.inf, -np.ones(n - 2)].astype(np.float32)
    args = (H, np.ones(n, np.float32), lb, -lb, A, -np.ones(m, np.float32),
            np.ones(m, np.float32))
    for name, want in (("highest", jax.lax.Precision.HIGHEST),
                       ("default", jax.lax.Precision.DEFAULT)):
        jaxpr = jax.make_jaxpr(lambda *a, name=name: qp_jax.solve_qp(
            *a, dense_head=dense_head, matmul_precision=name))(*args).jaxpr
        precs = _dot_precisions(jaxpr)
        assert len(precs) > 10
        assert all(p == (want, want) for p in precs), (name, set(precs))
