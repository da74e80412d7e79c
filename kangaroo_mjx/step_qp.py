"""The step-and-timing QP of one planner tick (paper eqs. qpSS / qpDS), condensed to a box QP.

Decision ``x = [tau, d_1, ..., d_K]`` (``n = 2K + 1``): ``tau = gamma = exp(T_rem / b)`` in
single support (exact timing, eq. DCM1SS) or ``tau = T_rem`` in double support (the coefficients
linearised about ``T_lin``, eq. DCMLinConst), and footstep ``k``'s offset ``d_k`` from its
predecessor in its region frame: ``p_k = p_{k-1} + R_k d_k`` with ``R_1 = R(yaw + theta)`` (the
region turned by theta about the stance foot) and ``R_k = R(yaw)`` for ``k >= 2``. The DCM
waypoints are affine in ``x`` and are eliminated, so every footstep region is a box on ``d_k``
and the whole problem is ``qp_jax.solve_box_qp``'s. ``planner_jax.step_problem`` assembles it;
the pieces are here, one function each (the module docstring of ``planner_jax`` gives the
design).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from kangaroo_mjx.dcm import ds_coefficients_linear, recursion_weights
from kangaroo_mjx.frames import rot2d

if TYPE_CHECKING:  # annotations only: planner_jax imports this module
    from kangaroo_mjx.planner_jax import NominalPlan, PlannerConfig, PlannerState


class StepQP(NamedTuple):
    """The condensed step-and-timing QP of one tick (see ``build_step_qp``).

    Attributes:
      H: [n, n], g: [n], lb: [n], ub: [n] with n = 2K + 1 (1/2 x'Hx + g'x, lb <= x <= ub).
      A: [m, n], l: [m], u: [m] general rows ``l <= A x <= u``: the cross-over limit of
        footstep 1 (``PlannerConfig.step_cross_max_m``; m = 0 without it).
      x_nom: [n] the nominal decision (tau_d, d_1,d, ...), used as fallback.
      u0_W: [2K] footsteps at d = 0 (the stance foot repeated) [m].
      M: [2K, 2K] footsteps u = u0 + M d.
      J: [2, n], r0: [2] terminal DCM xi_n = J x + r0 (affine model; exact in SS).
    """

    H: jax.Array
    g: jax.Array
    lb: jax.Array
    ub: jax.Array
    A: jax.Array
    l: jax.Array
    u: jax.Array
    x_nom: jax.Array
    u0_W: jax.Array
    M: jax.Array
    J: jax.Array
    r0: jax.Array


def side_signs(swing_left, K: int, dtype):
    """[K] +1 where footstep k is a left foot, -1 where right (alternating from the swing foot)."""
    s1 = jnp.where(swing_left, 1.0, -1.0).astype(dtype)
    return s1 * jnp.asarray([(-1.0) ** k for k in range(K)], dtype)


def region_bounds(cfg: PlannerConfig, swing_left, dtype=jnp.float32):
    """Box bounds on the footstep offsets d_k in their region frames.

    Footstep k's offset from its predecessor, expressed in R_k (rotated by theta for k = 1):
    x in [step_x_min_m, step_x_max_m]; y in [step_y_in_m, step_y_out_m] for a left foot and
    [-step_y_out_m, -step_y_in_m] for a right foot.

    Args:
      cfg: planner configuration.
      swing_left: [] bool, footstep 1 is a left foot.
      dtype: floating dtype.

    Returns:
      (lb [K, 2], ub [K, 2]).
    """
    sides = side_signs(swing_left, cfg.n_preview_steps, dtype)
    y_lo = jnp.where(sides > 0, cfg.step_y_in_m, -cfg.step_y_out_m)
    y_hi = jnp.where(sides > 0, cfg.step_y_out_m, -cfg.step_y_in_m)
    x_lo = jnp.full_like(sides, cfg.step_x_min_m)
    x_hi = jnp.full_like(sides, cfg.step_x_max_m)
    return jnp.stack([x_lo, y_lo], -1), jnp.stack([x_hi, y_hi], -1)


def timing_window(cfg: PlannerConfig, state: PlannerState, T_ss, T_ds):
    """Allowed remaining time [lo, hi] of the current phase and its nominal value [s].

    The phase's shortest duration is ``T_ss_min_s`` (``T_ds_min_s``) at the nominal cycle and
    follows a commanded faster one (a policy's f and r) in proportion, down to the absolute
    floor ``T_ss_floor_s`` (``T_ds_floor_s``; None: the minimum itself):
    ``clip(T_min T / T_nom, T_floor, T_min)`` with
    ``T`` the commanded phase duration, so the baseline's window (nominal f and r) is the
    paper's ``[T_min, T_max]`` and a policy may step faster than the baseline can. ``lo``
    never drops below one sample ``dt_s``, so a phase always ends (``T_rem -> 0``).
    """
    t = state.t_phase_s
    T_ss_nom = cfg.r_ss_nom / cfg.f_nom_hz
    T_ds_nom = (1.0 - cfg.r_ss_nom) / cfg.f_nom_hz
    def floor(T, T_nom, T_min, T_floor):  # the nominal cycle exactly (no rounding) at T_nom
        ratio = jnp.where(jnp.abs(T - T_nom) <= 1e-6 * T_nom, 1.0, T / T_nom)
        return jnp.clip(T_min * ratio, T_floor, T_min)

    ss_floor = cfg.T_ss_min_s if cfg.T_ss_floor_s is None else cfg.T_ss_floor_s
    ds_floor = cfg.T_ds_min_s if cfg.T_ds_floor_s is None else cfg.T_ds_floor_s
    ss_min = floor(T_ss, T_ss_nom, cfg.T_ss_min_s, ss_floor)
    ds_min = floor(T_ds, T_ds_nom, cfg.T_ds_min_s, ds_floor)
    T_min = jnp.where(state.in_ss, ss_min, ds_min)
    T_max = jnp.where(state.in_ss, cfg.T_ss_max_s, cfg.T_ds_max_s)
    lo = jnp.maximum(T_min - t, cfg.dt_s)
    hi = jnp.maximum(T_max - t, lo + 1e-3)
    T_nom = jnp.clip(jnp.where(state.in_ss, T_ss, T_ds) - t, lo, hi)
    return lo, hi, T_nom


def terminal_weight_scale(cfg: PlannerConfig) -> float:
    """``exp(-2 K / (f_nom b))``: inverse squared DCM amplification over K nominal cycles.

    Multiplying the terminal weight by it makes ``w_xi`` weigh the terminal DCM error as the
    initial-DCM offset that would cause it (a constant per configuration, so the cost does not
    jump at phase switches), which keeps the condensed Hessian well conditioned.
    """
    return math.exp(-2.0 * cfg.n_preview_steps / (cfg.f_nom_hz * cfg.b_s))


def footstep_map(yaw_rad, theta_rad, p_stance_W, K: int, dtype):
    """Footsteps as an affine map of the region-frame offsets: ``u = u0 + M d``.

    ``p_k = p_{k-1} + R_k d_k`` with ``R_1 = R(yaw + theta)`` (footstep 1's region rotated by
    theta about the stance foot) and ``R_k = R(yaw)`` for ``k >= 2``, from ``p_0 = p_stance``.

    Args:
      yaw_rad: [] heading [rad].
      theta_rad: [] region rotation [rad].
      p_stance_W: [2] stance foot [m].
      K: number of previewed footsteps.
      dtype: floating dtype.

    Returns:
      (u0_W [2K] the stance foot repeated [m], M [2K, 2K] block lower-triangular, blocks [K, 2, 2]
      the rotations R_k).
    """
    R_h = rot2d(yaw_rad).astype(dtype)
    blocks = [rot2d(yaw_rad + theta_rad).astype(dtype)] + [R_h] * (K - 1)
    M = jnp.zeros((2 * K, 2 * K), dtype)
    for k in range(K):
        for j in range(k + 1):
            M = M.at[2 * k:2 * k + 2, 2 * j:2 * j + 2].set(blocks[j])
    return jnp.tile(p_stance_W, K), M, jnp.stack(blocks)


def first_phase_dcm(in_ss, c0_W, c1_W, xi1_W, T_lin_s, b):
    """End DCM of the first (current) phase as an affine function of its timing variable tau:
    ``xi_2 = e_const + e_lin tau``.

    Single support (paper eq. DCM1SS, exact): ``tau = gamma``, ``xi_2 = (1 - gamma) p + gamma
    xi_1`` with ``p = c1`` the stance foot. Double support (paper eq. DCMLinConst): ``tau = T``,
    ``xi_2 ~ (alpha_l v_1 + beta_l p_{j+1} + gamma_l xi_1) T + (alpha_c v_1 + ...)``, the
    coefficients linearised about ``T_lin`` (``ds_coefficients_linear``).

    Args:
      in_ss: [] bool.
      c0_W, c1_W: [2] the first phase's VRP start (current VRP in DS) and the stance foot [m].
      xi1_W: [2] DCM start xi_1 [m].
      T_lin_s: [] DS linearisation point [s].
      b: time constant [s].

    Returns:
      (e_const [2], e_lin [2]).
    """
    (ac, bc, gc), (al, bl, gl) = ds_coefficients_linear(T_lin_s, b)
    e_lin_ds = al * c0_W + bl * c1_W + gl * xi1_W
    e_const_ds = ac * c0_W + bc * c1_W + gc * xi1_W - e_lin_ds * T_lin_s
    e_lin = jnp.where(in_ss, xi1_W - c1_W, e_lin_ds)
    e_const = jnp.where(in_ss, c1_W, e_const_ds)
    return e_const, e_lin


def terminal_dcm_map(cfg: PlannerConfig, nom: NominalPlan, e_const, e_lin, u0_W, M):
    """The terminal DCM ``xi_n = J x + r0`` of the decision ``x = [tau, d]`` (condensed QP).

    The remaining phases (fixed durations) map ``xi_2`` and the VRP waypoints ``v_2..`` to
    ``xi_n`` (``recursion_weights``); the waypoints select from ``(c0, c1, u_1..u_K)``.

    Args:
      cfg: planner configuration.
      nom: nominal plan of this tick.
      e_const, e_lin: [2] the first phase's ``xi_2 = e_const + e_lin tau`` (``first_phase_dcm``).
      u0_W: [2K], M: [2K, 2K] the footstep map (``footstep_map``).

    Returns:
      (J [2, n], r0 [2]) with n = 2K + 1.
    """
    dtype = u0_W.dtype
    phi_r, psi_r = recursion_weights(nom.T_phases_s[1:], cfg.b_s)
    w_slots = psi_r @ nom.selection[1:]  # [K + 2]
    B_u = jnp.kron(w_slots[2:][None, :], jnp.eye(2, dtype=dtype))  # [2, 2K]
    r0 = phi_r * e_const + w_slots[0] * nom.slots_W[0] + w_slots[1] * nom.slots_W[1] + B_u @ u0_W
    J = jnp.concatenate([(phi_r * e_lin)[:, None], B_u @ M], axis=1)
    return J, r0


def timing_bounds(cfg: PlannerConfig, in_ss, T_lo_s, T_hi_s, T_nom_s, T_lin_s, b):
    """Target and bounds of the timing variable: ``tau = gamma = exp(T / b)`` in SS (the paper's
    ``e^{T_min/b} <= gamma <= e^{T_max/b}``) or ``tau = T`` in DS, where the window is also held
    within ``ds_lin_max_dev_s`` of the linearisation point.

    Returns:
      (tau_d [], tau_lo [], tau_hi []).
    """
    tau_d = jnp.where(in_ss, jnp.exp(T_nom_s / b), T_nom_s)
    ds_lo = jnp.maximum(T_lo_s, T_lin_s - cfg.ds_lin_max_dev_s)
    ds_hi = jnp.minimum(T_hi_s, T_lin_s + cfg.ds_lin_max_dev_s)
    tau_lo = jnp.where(in_ss, jnp.exp(T_lo_s / b), ds_lo)
    tau_hi = jnp.where(in_ss, jnp.exp(T_hi_s / b), ds_hi)
    return tau_d, tau_lo, jnp.maximum(tau_hi, tau_lo * (1 + 1e-6) + 1e-6)


def step_cost(cfg: PlannerConfig, in_ss, tau_d, M, du0_W, J, r0, xi_end_des_W):
    """Hessian and gradient of the paper's cost (eqs. qpSS / qpDS) in ``x = [tau, d]``:
    ``w_tau (tau - tau_d)^2 + w_step ||u - u_d||^2 + w_xi ||xi_n - xi_n,d||^2``.

    ``w_tau`` is ``w_gamma`` (SS) or ``w_T`` (DS); ``w_xi`` is scaled by
    ``terminal_weight_scale`` with ``normalize_terminal_weight``.

    Args:
      cfg: planner configuration.
      in_ss: [] bool.
      tau_d: [] timing target.
      M: [2K, 2K] footstep map; du0_W: [2K] ``u0 - u_d`` [m].
      J: [2, n], r0: [2] terminal DCM map; xi_end_des_W: [2] its target [m].

    Returns:
      (H [n, n], g [n]) of ``1/2 x'Hx + g'x``.
    """
    n = J.shape[1]
    dtype = J.dtype
    w_xi = cfg.w_xi * (terminal_weight_scale(cfg) if cfg.normalize_terminal_weight else 1.0)
    w_tau = jnp.where(in_ss, cfg.w_gamma, cfg.w_T)
    e_tau = jnp.zeros((n,), dtype).at[0].set(1.0)
    P_d = jnp.zeros((n, n - 1), dtype).at[1:].set(jnp.eye(n - 1, dtype=dtype))  # x -> d
    H = 2.0 * (w_tau * jnp.outer(e_tau, e_tau) + cfg.w_step * P_d @ M.T @ M @ P_d.T
               + w_xi * J.T @ J)
    g = 2.0 * (-w_tau * tau_d * e_tau + cfg.w_step * P_d @ (M.T @ du0_W)
               + w_xi * J.T @ (r0 - xi_end_des_W))
    return H, g


def pin_timing(H, g, lb, ub, tau_fix):
    """The QP with tau fixed at ``tau_fix`` (RL mode): its coupling moves into g, and an
    identity row with a box around ``tau_fix`` keeps the problem's shape (exact for the other
    variables).

    Returns:
      (H, g, lb, ub).
    """
    g = g + H[:, 0] * tau_fix
    H = H.at[0, :].set(0.0).at[:, 0].set(0.0).at[0, 0].set(1.0)
    return H, g.at[0].set(-tau_fix), lb.at[0].set(tau_fix - 1.0), ub.at[0].set(tau_fix + 1.0)


def build_step_qp(cfg: PlannerConfig, state: PlannerState, nom: NominalPlan, xi1_W, theta_rad,
                  *, T_lo_s, T_hi_s, T_nom_s, T_lin_s, adapt_timing: bool = True,
                  T_fixed_s=None) -> StepQP:
    """Condensed step-and-timing QP (paper eqs. qpSS / qpDS) as a box QP.

    Args:
      cfg: planner configuration.
      state: planner state.
      nom: nominal plan of this tick (its first duration is ignored here).
      xi1_W: [2] DCM start xi_1 = xi_1,d + xi_step [m].
      theta_rad: [] rotation of footstep 1's region about the stance foot [rad].
      T_lo_s, T_hi_s: [] allowed remaining time [s].
      T_nom_s: [] nominal remaining time (timing cost target) [s].
      T_lin_s: [] DS linearisation point [s].
      adapt_timing: static; False pins tau (RL mode, timing term off).
      T_fixed_s: [] remaining time to pin to when ``adapt_timing`` is False [s].

    Returns:
      StepQP.
    """
    K = cfg.n_preview_steps
    b = cfg.b_s
    dtype = xi1_W.dtype
    u0, M, blocks = footstep_map(state.yaw_rad, theta_rad, state.p_stance_W, K, dtype)
    e_const, e_lin = first_phase_dcm(state.in_ss, nom.slots_W[0], nom.slots_W[1], xi1_W,
                                     T_lin_s, b)
    J, r0 = terminal_dcm_map(cfg, nom, e_const, e_lin, u0, M)
    tau_d, tau_lo, tau_hi = timing_bounds(cfg, state.in_ss, T_lo_s, T_hi_s, T_nom_s, T_lin_s, b)
    H, g = step_cost(cfg, state.in_ss, tau_d, M, u0 - nom.footsteps_W.reshape(-1), J, r0,
                     nom.xi_end_W)
    d_lb, d_ub = region_bounds(cfg, state.swing_left, dtype)
    lb = jnp.concatenate([jnp.reshape(tau_lo, (1,)), d_lb.reshape(-1)])
    ub = jnp.concatenate([jnp.reshape(tau_hi, (1,)), d_ub.reshape(-1)])
    if not adapt_timing:
        tau_d = jnp.where(state.in_ss, jnp.exp(T_fixed_s / b), T_fixed_s)
        H, g, lb, ub = pin_timing(H, g, lb, ub, tau_d)

    # nominal offsets d_k = R_k' (u_k,d - u_k-1,d): M is block lower-triangular, no solve needed
    prev = jnp.concatenate([state.p_stance_W[None], nom.footsteps_W[:-1]], 0)
    d_nom = jnp.einsum("kji,kj->ki", blocks, nom.footsteps_W - prev).reshape(-1)
    x_nom = jnp.concatenate([jnp.reshape(tau_d, (1,)), jnp.clip(d_nom, d_lb.reshape(-1),
                                                                d_ub.reshape(-1))])
    x_nom = x_nom.at[0].set(jnp.clip(x_nom[0], lb[0], ub[0]))
    A, l, u = cross_limit_rows(cfg, state.swing_left, theta_rad, 2 * K + 1, dtype)
    return StepQP(*(a.astype(dtype) for a in (H, g, lb, ub, A, l, u, x_nom, u0, M, J, r0)))


def cross_limit_rows(cfg: PlannerConfig, swing_left, theta_rad, n: int, dtype):
    """The cross-over limit as a general row of the QP: footstep 1 may lie at most
    ``step_cross_max_m`` across the stance foot's line (heading frame).

    Footstep 1's lateral offset from the stance foot in the heading frame, toward the swing
    foot's own side, is ``s (R(theta) d_1)_y = s (sin(theta) d_1x + cos(theta) d_1y)`` (``s`` =
    +1 for a left swing foot); the row keeps it ``>= -step_cross_max_m``. With theta = 0 the
    region's ``step_y_in_m`` bound already keeps it positive, so the row is inactive.

    Returns:
      (A [m, n], l [m], u [m]) with m = 1, or m = 0 where ``step_cross_max_m`` is None.
    """
    if cfg.step_cross_max_m is None:  # static: no row
        return jnp.zeros((0, n), dtype), jnp.zeros((0,), dtype), jnp.zeros((0,), dtype)
    s = jnp.where(swing_left, 1.0, -1.0).astype(dtype)
    th = jnp.asarray(theta_rad, dtype)
    row = jnp.zeros((1, n), dtype).at[0, 1].set(s * jnp.sin(th)).at[0, 2].set(s * jnp.cos(th))
    return (row, jnp.full((1,), -cfg.step_cross_max_m, dtype),
            jnp.full((1,), jnp.inf, dtype))
