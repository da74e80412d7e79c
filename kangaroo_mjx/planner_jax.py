"""DCM/VRP step-and-timing planner (Egle et al. 2024, section III-B), as pure JAX functions.

Everything here is jit- and vmap-able: the configuration ``PlannerConfig`` is static (hashable,
resolved once), the state ``PlannerState`` and the outputs are small ``flax.struct`` pytrees, and
phase events (single/double support, stance switches) are masks, never Python branches on traced
values. Frames and units follow ``kangaroo_mjx.frames``; the planner works in the horizontal
plane (``[2]`` vectors), with the VRP and DCM heights equal to the constant CoM height
``dz = com_height_m`` (``b = sqrt(dz / g)``).

Design (what a tick does, ``plan_tick``)
---------------------------------------
1. **Timing.** ``T_ss = r / f``, ``T_ds = (1 - r) / f``: one *walking cycle* is one step, a single
   support (SS) followed by a double support (DS), so ``f`` is the step frequency [Hz] and ``r``
   the single-support ratio. The first phase of the preview lasts the remaining time ``T_rem``.
2. **Nominal gait** (``nominal_plan``). ``K = n_preview_steps`` future footsteps, each one step
   ``v_ref / f`` further along ``v_ref`` and alternately ``+-step_width_m`` to the side of its
   predecessor, starting from the measured stance foot. Phases: ``2K + 1``, waypoints ``2K + 2``.
   The waypoint -> footstep map is the paper's rule ``j = ceil(i/2)`` (current SS) or
   ``j = floor(i/2 + 1)`` (current DS), over the footstep list ``[p_stance, u_1..u_K]`` (SS) or
   ``[v_1, p_stance, u_1..u_K]`` (DS, where the first VRP is the current one, ``v_1 = v(t_1)``).
   The terminal DCM ``xi_n,d`` is the midpoint of the last two nominal footsteps; the backward
   recursion from it gives ``xi_1,d``.
3. **Ankle / step split** (``split_dcm_error``). The DCM error ``xi - xi_1,d`` is projected exactly
   onto the set the ankle strategy can correct: with VRP offsets inside the foot rectangle
   ``[-l, l] x [-w, w]`` in every previewed phase and zero error at the end of the preview, that
   set is the rectangle scaled by ``kappa = 1 - exp(-T_h / b)`` (``T_h``: preview duration), since
   the backward coefficients are non-negative and sum to one with ``gamma = exp(-T/b)``
   (the paper's multi-phase extension of ``Xi_ankle``). Projection onto a rectangle in the foot
   frame is a clip. ``xi_1 = xi_1,d + xi_step``.
4. **Step-and-timing QP** (``build_step_qp``), condensed: the DCM waypoints are affine in the
   decision variables and are eliminated. Variables ``x = [tau, d_1, ..., d_K]`` (``n = 2K + 1``):
   ``tau = gamma = exp(T_rem / b)`` in SS (exact, ``xi_2 = (1 - gamma) p + gamma xi_1``,
   ``T* = b ln gamma``) or ``tau = T_rem`` in DS (coefficients linearised at ``T_lin``, the current
   remaining time, and ``|T - T_lin| <= ds_lin_max_dev_s`` so that the linearisation stays valid);
   ``d_k`` is footstep ``k``'s offset from its predecessor in its region frame:
   ``p_k = p_{k-1} + R_k d_k`` with ``R_1 = R(yaw + theta)`` (region rotated by ``theta`` about the
   stance foot) and ``R_k = R(yaw)`` for ``k >= 2``. Every footstep region is then a box on
   ``d_k`` and the whole QP is a box QP (``qp_jax.solve_box_qp``). Cost (paper eq. qpSS/qpDS):
   ``w_tau (tau - tau_d)^2 + sum_k ||p_k - p_k,d||^2_Wp + ||xi_n - xi_n,d||^2_Wxi``.
   With ``normalize_terminal_weight`` the terminal weight is multiplied by
   ``terminal_weight_scale = exp(-2 K / (f_nom b))``, the inverse squared amplification of an
   initial DCM offset over K nominal cycles, so ``w_xi`` weighs an initial-DCM-equivalent
   offset and the condensed Hessian stays well conditioned in float32.
   In RL mode (``adapt_timing=False``) the timing term is off and ``tau`` is pinned to the value
   given by ``(f, r)``.
5. **References** for the next sample ``t_s = dt_s`` (paper eqs. currVRP, xiref) and the DCM
   tracking law ``v = v_ref + (1 + b K_xi)(xi - xi_ref)`` (``dcm_tracking_vrp``).
6. **State update**: time advances by ``dt_s``; when ``T_rem`` runs out the phase switches
   (SS -> DS: the swing foot lands on the planned footstep; DS -> SS: the trailing foot lifts).
   A walking controller that detects touchdown from contacts runs ``plan_tick`` with
   ``advance=False`` and then ``advance_phase`` with its touchdown flag.

Deviation from the paper, on purpose: the paper writes the DS linearisation as
``gamma ~ gamma_c + gamma_l T`` with ``gamma_c = exp(T0/b)``, which is only a Taylor expansion if
``T`` means ``T - T0``; here it is ``c(T) ~ c(T_lin) + c'(T_lin) (T - T_lin)`` throughout.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from kangaroo_mjx import qp_jax
from kangaroo_mjx.dcm import (
    backward_coefficients,
    backward_recursion,
    dcm_tracking_vrp,
    ds_coefficients_linear,
    forward_recursion,
    next_sample_references,
    phase_coefficients,
    recursion_weights,
    step_time_from_gamma,
)
from kangaroo_mjx.frames import heading_axes, rot2d
from kangaroo_mjx.step_qp import (
    StepQP,
    build_step_qp,
    cross_limit_rows,
    first_phase_dcm,
    footstep_map,
    pin_timing,
    region_bounds,
    side_signs,
    step_cost,
    terminal_dcm_map,
    terminal_weight_scale,
    timing_bounds,
    timing_window,
)
from kangaroo_mjx.validation import check_range

# the public API of the planner library: this module's own and its siblings' (``dcm``: the DCM
# closed forms, ``step_qp``: the step-and-timing QP)
__all__ = [
    "PlannerConfig", "PlannerState", "NominalPlan", "PlanRefs", "StepProblem", "StepQP",
    "phase_coefficients", "backward_coefficients", "forward_recursion", "backward_recursion",
    "recursion_weights", "ds_coefficients_linear", "dcm_tracking_vrp", "step_time_from_gamma",
    "next_sample_references", "phase_durations", "selection_matrices", "nominal_plan",
    "split_dcm_error", "gate_timing", "region_bounds", "timing_window", "timing_bounds",
    "terminal_weight_scale", "footstep_map", "first_phase_dcm", "terminal_dcm_map",
    "step_cost", "pin_timing", "build_step_qp", "cross_limit_rows", "side_signs", "init_state",
    "switch_phase",
    "step_problem", "plan_tick", "advance_phase",
]

GRAVITY_MPS2 = 9.81


# ----------------------------------------------------------------------------------------------
# configuration and state
# ----------------------------------------------------------------------------------------------
@struct.dataclass
class PlannerConfig:
    """Static planner configuration (hashable; pass it as a static argument).

    Defaults are the project's nominal gait for a Kangaroo-class robot, so that the planner runs
    without a robot model. The walking controller builds its config from the model instead
    (``controller.default_planner_config``: CoM height, gravity, timestep and sole size from
    ``robot.RobotInfo``); tests/test_controller.py checks that these defaults agree with the
    model's figures.
    """

    com_height_m: float = struct.field(pytree_node=False, default=0.83)
    gravity_mps2: float = struct.field(pytree_node=False, default=GRAVITY_MPS2)
    dt_s: float = struct.field(pytree_node=False, default=0.001)
    n_preview_steps: int = struct.field(pytree_node=False, default=3)
    # nominal gait: one walking cycle = one SS + one DS, f = 1 / cycle time
    f_nom_hz: float = struct.field(pytree_node=False, default=1.6)
    r_ss_nom: float = struct.field(pytree_node=False, default=0.8)
    step_width_m: float = struct.field(pytree_node=False, default=0.2938)
    # fraction of the stance foot's lateral offset from the walking line (the reference path)
    # that each nominal step removes; 0 = footsteps relative to the stance foot only
    lateral_line_gain: float = struct.field(pytree_node=False, default=0.0)
    f_min_hz: float = struct.field(pytree_node=False, default=0.8)
    f_max_hz: float = struct.field(pytree_node=False, default=3.0)
    r_ss_min: float = struct.field(pytree_node=False, default=0.5)
    r_ss_max: float = struct.field(pytree_node=False, default=0.95)
    # foot (ankle strategy)
    foot_half_length_m: float = struct.field(pytree_node=False, default=0.105)
    foot_half_width_m: float = struct.field(pytree_node=False, default=0.045)
    ankle_margin: float = struct.field(pytree_node=False, default=0.8)
    # step region: offset of a footstep from its predecessor, in the region frame [m]
    step_x_min_m: float = struct.field(pytree_node=False, default=-0.30)
    step_x_max_m: float = struct.field(pytree_node=False, default=0.40)
    step_y_in_m: float = struct.field(pytree_node=False, default=0.18)
    step_y_out_m: float = struct.field(pytree_node=False, default=0.45)
    # the farthest footstep 1 may lie across the stance foot's line when its region is turned
    # (a cross-over step; step_qp.cross_limit_rows) [m]; None: no limit
    step_cross_max_m: float | None = struct.field(pytree_node=False, default=None)
    # timing bounds [s]; the minima follow a commanded faster cycle down to the floors
    # (step_qp.timing_window)
    T_ss_min_s: float = struct.field(pytree_node=False, default=0.25)
    T_ss_max_s: float = struct.field(pytree_node=False, default=1.0)
    T_ds_min_s: float = struct.field(pytree_node=False, default=0.05)
    T_ds_max_s: float = struct.field(pytree_node=False, default=0.30)
    # None: the minimum itself (no phase shorter than T_ss_min_s / T_ds_min_s)
    T_ss_floor_s: float | None = struct.field(pytree_node=False, default=None)
    T_ds_floor_s: float | None = struct.field(pytree_node=False, default=None)
    ds_lin_max_dev_s: float = struct.field(pytree_node=False, default=0.04)
    # QP weights
    w_gamma: float = struct.field(pytree_node=False, default=1.0)
    w_T: float = struct.field(pytree_node=False, default=50.0)
    w_step: float = struct.field(pytree_node=False, default=1.0)
    w_xi: float = struct.field(pytree_node=False, default=1e4)
    normalize_terminal_weight: bool = struct.field(pytree_node=False, default=True)
    # the step QP's solver settings (qp_jax.solve_box_qp)
    solver: qp_jax.SolverOptions = struct.field(pytree_node=False,
                                                default=qp_jax.SolverOptions(max_iter=40))
    # DCM tracking gain [1/s]
    K_xi: float = struct.field(pytree_node=False, default=3.0)

    def __post_init__(self):
        if not isinstance(self.solver, qp_jax.SolverOptions):
            raise ValueError(f"solver must be a qp_jax.SolverOptions, got {self.solver!r}")
        self.solver.resolve(2 * self.n_preview_steps + 1, jnp.float32)  # names a bad option
        check_range("com_height_m", self.com_height_m, 0.0, 5.0, lo_open=True, unit="m")
        check_range("gravity_mps2", self.gravity_mps2, 0.0, 100.0, lo_open=True, unit="m/s^2")
        check_range("dt_s", self.dt_s, 0.0, 0.1, lo_open=True, unit="s")
        if not isinstance(self.n_preview_steps, int) or not 1 <= self.n_preview_steps <= 10:
            raise ValueError(f"n_preview_steps must be an int in [1, 10], "
                             f"got {self.n_preview_steps!r}")
        check_range("f_min_hz", self.f_min_hz, 0.0, math.inf, lo_open=True, unit="Hz")
        check_range("f_max_hz", self.f_max_hz, self.f_min_hz, math.inf, unit="Hz")
        check_range("f_nom_hz", self.f_nom_hz, self.f_min_hz, self.f_max_hz, unit="Hz")
        check_range("r_ss_min", self.r_ss_min, 0.0, 1.0, lo_open=True, hi_open=True)
        check_range("r_ss_max", self.r_ss_max, self.r_ss_min, 1.0, hi_open=True)
        check_range("r_ss_nom", self.r_ss_nom, self.r_ss_min, self.r_ss_max)
        check_range("step_width_m", self.step_width_m, 0.0, 2.0, unit="m")
        check_range("lateral_line_gain", self.lateral_line_gain, 0.0, 1.0)
        for name in ("foot_half_length_m", "foot_half_width_m"):
            check_range(name, getattr(self, name), 0.0, 1.0, lo_open=True, unit="m")
        check_range("ankle_margin", self.ankle_margin, 0.0, 1.0)
        check_range("step_x_max_m", self.step_x_max_m, self.step_x_min_m, 5.0, lo_open=True,
                    unit="m")
        check_range("step_y_in_m", self.step_y_in_m, -5.0, 5.0, unit="m")
        check_range("step_y_out_m", self.step_y_out_m, self.step_y_in_m, 5.0, lo_open=True,
                    unit="m")
        if self.step_cross_max_m is not None:
            check_range("step_cross_max_m", self.step_cross_max_m, 0.0, 2.0, unit="m")
        check_range("T_ss_min_s", self.T_ss_min_s, self.dt_s, 10.0, unit="s")
        check_range("T_ss_max_s", self.T_ss_max_s, self.T_ss_min_s, 10.0, lo_open=True, unit="s")
        check_range("T_ds_min_s", self.T_ds_min_s, self.dt_s, 10.0, unit="s")
        check_range("T_ds_max_s", self.T_ds_max_s, self.T_ds_min_s, 10.0, lo_open=True, unit="s")
        for name in ("T_ss_floor_s", "T_ds_floor_s"):
            if getattr(self, name) is not None:
                check_range(name, getattr(self, name), self.dt_s,
                            getattr(self, name.replace("floor", "min")), unit="s")
        check_range("ds_lin_max_dev_s", self.ds_lin_max_dev_s, 0.0, 1.0, lo_open=True, unit="s")
        for name in ("w_gamma", "w_T", "w_xi"):
            check_range(name, getattr(self, name), 0.0, math.inf)
        check_range("w_step", self.w_step, 0.0, math.inf, lo_open=True)
        check_range("K_xi", self.K_xi, 0.0, math.inf, unit="1/s")

    @property
    def b_s(self) -> float:
        """Time constant b = sqrt(dz / g) [s]."""
        return math.sqrt(self.com_height_m / self.gravity_mps2)

    @property
    def n_phases(self) -> int:
        """Number of previewed transition phases, 2K + 1."""
        return 2 * self.n_preview_steps + 1


@struct.dataclass
class PlannerState:
    """Planner state of one robot (add a leading batch axis under vmap).

    Attributes:
      t_phase_s: [] time since the current phase began [s].
      T_rem_s: [] remaining time of the current phase in the current plan [s].
      in_ss: [] bool, single support now.
      swing_left: [] bool, the left foot swings in the current SS (or the next one, in DS).
      p_stance_W: [2] support foot in SS, leading (new support) foot in DS [m].
      p_trail_W: [2] the other foot: swing lift-off point in SS, trailing foot in DS [m].
      v1_W: [2] current VRP reference (horizontal) [m].
      yaw_rad: [] walking heading [rad].
      footsteps_W: [K, 2] last planned footsteps u_1..u_K [m].
      p_line_W: [2] a point of the walking line (the reference path along the heading), which
        moves with the reference velocity; see ``PlannerConfig.lateral_line_gain`` [m].
    """

    t_phase_s: jax.Array
    T_rem_s: jax.Array
    in_ss: jax.Array
    swing_left: jax.Array
    p_stance_W: jax.Array
    p_trail_W: jax.Array
    v1_W: jax.Array
    yaw_rad: jax.Array
    footsteps_W: jax.Array
    p_line_W: jax.Array


class NominalPlan(NamedTuple):
    """Nominal gait over the preview (see ``nominal_plan``).

    Attributes:
      footsteps_W: [K, 2] nominal footsteps u_1..u_K [m].
      slots_W: [K + 2, 2] (c0, c1, u_1..u_K): the points the waypoints select from [m].
      selection: [2K + 2, K + 2] waypoint -> slot selection (paper's cSS/cDS index rule).
      T_phases_s: [2K + 1] phase durations, the first being T_rem [s].
      v_W: [2K + 2, 2] VRP waypoints (horizontal) [m].
      xi_end_W: [2] terminal DCM xi_n,d [m].
      xi_W: [2K + 2, 2] DCM waypoints of the backward recursion; xi_W[0] = xi_1,d [m].
    """

    footsteps_W: jax.Array
    slots_W: jax.Array
    selection: jax.Array
    T_phases_s: jax.Array
    v_W: jax.Array
    xi_end_W: jax.Array
    xi_W: jax.Array


@struct.dataclass
class PlanRefs:
    """Outputs of one planner tick (add a leading batch axis under vmap).

    Attributes:
      v_ref_W: [3] VRP reference for the next sample [m].
      xi_ref_W: [3] DCM reference for the next sample [m].
      xi1_W: [2] DCM start of the adapted plan, xi_1,d + xi_step [m].
      xi1_des_W: [2] DCM start of the nominal plan, xi_1,d [m].
      xi_ankle_W: [2] part of the DCM error left to the ankle strategy [m].
      xi_step_W: [2] part of the DCM error corrected by stepping [m].
      footsteps_W: [K, 2] adapted footsteps [m].
      footsteps_nom_W: [K, 2] nominal footsteps [m].
      xi_end_W: [2] terminal DCM of the adapted plan, xi_n [m].
      xi_end_des_W: [2] nominal terminal DCM, xi_n,d [m].
      xi_waypoints_W: [2K + 2, 2] DCM waypoints of the adapted plan (exact recursion) [m].
      T_rem_s: [] adapted remaining time T* of the current phase [s].
      T_rem_nom_s: [] nominal remaining time [s].
      qp_status: [] int32 qp_jax status; on failure the nominal plan is used.
    """

    v_ref_W: jax.Array
    xi_ref_W: jax.Array
    xi1_W: jax.Array
    xi1_des_W: jax.Array
    xi_ankle_W: jax.Array
    xi_step_W: jax.Array
    footsteps_W: jax.Array
    footsteps_nom_W: jax.Array
    xi_end_W: jax.Array
    xi_end_des_W: jax.Array
    xi_waypoints_W: jax.Array
    T_rem_s: jax.Array
    T_rem_nom_s: jax.Array
    qp_status: jax.Array


# ----------------------------------------------------------------------------------------------
# gait
# ----------------------------------------------------------------------------------------------
def phase_durations(f_hz, r_ss):
    """(T_ss, T_ds) [s] of a walking cycle of frequency f [Hz] with single-support ratio r."""
    check_range("f_hz", f_hz, 0.0, math.inf, lo_open=True, unit="Hz")
    check_range("r_ss", r_ss, 0.0, 1.0, lo_open=True, hi_open=True)
    return r_ss / f_hz, (1.0 - r_ss) / f_hz


def selection_matrices(K: int) -> tuple[np.ndarray, np.ndarray]:
    """Waypoint -> slot selection for current SS and current DS (paper eq. foot2v).

    Slots: 0 = c0, 1 = c1, 1 + k = u_k. SS footstep list [p_stance, u_1..]: footstep j -> slot
    0 for j = 1, slot j for j >= 2. DS footstep list [v_1, p_stance, u_1..]: footstep j -> slot
    j - 1.
    """
    n_wp = 2 * K + 2
    S_ss = np.zeros((n_wp, K + 2))
    S_ds = np.zeros((n_wp, K + 2))
    for i in range(1, n_wp + 1):
        j_ss = math.ceil(i / 2)
        j_ds = math.floor(i / 2 + 1)
        S_ss[i - 1, 0 if j_ss == 1 else j_ss] = 1.0
        S_ds[i - 1, j_ds - 1] = 1.0
    return S_ss, S_ds


def nominal_plan(cfg: PlannerConfig, state: PlannerState, v_ref_W, f_hz, r_ss, T_rem_s
                 ) -> NominalPlan:
    """Nominal gait over the preview and its backward DCM recursion.

    Args:
      cfg: planner configuration.
      state: planner state (stance foot, phase, current VRP, heading).
      v_ref_W: [2] reference walking velocity [m/s].
      f_hz: [] step frequency [Hz].
      r_ss: [] single-support ratio.
      T_rem_s: [] duration of the first (current) phase [s].

    Returns:
      NominalPlan.
    """
    K = cfg.n_preview_steps
    b = cfg.b_s
    dtype = state.p_stance_W.dtype
    T_ss, T_ds = phase_durations(f_hz, r_ss)
    fwd_W, left_W = heading_axes(state.yaw_rad)
    step_W = jnp.asarray(v_ref_W, dtype) / f_hz
    sides = side_signs(state.swing_left, K, dtype)
    # lateral placement (heading frame, relative to the walking line): footstep k sits at
    # side_k w / 2 plus the stance foot's offset e from its own line position, decayed by
    # (1 - g)^k; g = 0 gives the stance-relative gait (each step +-w from its predecessor)
    w = cfg.step_width_m
    stance_lat = jnp.dot(state.p_stance_W - state.p_line_W, left_W)
    e = stance_lat + sides[0] * (0.5 * w)
    decay = jnp.asarray([(1.0 - cfg.lateral_line_gain) ** (k + 1) for k in range(K)], dtype)
    lat = sides * (0.5 * w) + decay * e
    ks = jnp.arange(1, K + 1, dtype=dtype)
    footsteps = (state.p_stance_W[None, :] + ks[:, None] * step_W[None, :]
                 + (lat - stance_lat)[:, None] * left_W[None, :])
    c0 = jnp.where(state.in_ss, state.p_stance_W, state.v1_W)
    c1 = state.p_stance_W
    slots = jnp.concatenate([c0[None], c1[None], footsteps], 0)
    S_ss, S_ds = selection_matrices(K)
    S = jnp.where(state.in_ss, jnp.asarray(S_ss, dtype), jnp.asarray(S_ds, dtype))
    v_W = S @ slots
    rest = jnp.where(state.in_ss, jnp.tile(jnp.stack([T_ds, T_ss]), K),
                     jnp.tile(jnp.stack([T_ss, T_ds]), K))
    T_phases = jnp.concatenate([jnp.reshape(T_rem_s, (1,)).astype(dtype), rest.astype(dtype)])
    prev_last = footsteps[-2] if K >= 2 else state.p_stance_W
    xi_end = 0.5 * (prev_last + footsteps[-1])
    xi_W = backward_recursion(v_W, T_phases, xi_end, b)
    return NominalPlan(footsteps, slots, S, T_phases, v_W, xi_end, xi_W)


def split_dcm_error(cfg: PlannerConfig, xi_err_W, yaw_rad, T_horizon_s):
    """Exact projection of a DCM error onto the ankle-correctable rectangle.

    The set is ``kappa * [-l, l] x [-w, w]`` in the foot (heading) frame, with
    ``l, w = ankle_margin * foot half sizes`` and ``kappa = 1 - exp(-T_horizon / b)``.

    Args:
      cfg: planner configuration.
      xi_err_W: [2] DCM error xi - xi_1,d [m].
      yaw_rad: [] foot / heading yaw [rad].
      T_horizon_s: [] preview duration [s].

    Returns:
      (xi_ankle_W [2], xi_step_W [2]) with xi_ankle + xi_step = xi_err.
    """
    kappa = 1.0 - jnp.exp(-T_horizon_s / cfg.b_s)
    half = kappa * cfg.ankle_margin * jnp.asarray([cfg.foot_half_length_m,
                                                   cfg.foot_half_width_m], xi_err_W.dtype)
    R = rot2d(yaw_rad)
    e_F = R.T @ xi_err_W
    ankle_F = jnp.clip(e_F, -half, half)
    xi_ankle = R @ ankle_F
    return xi_ankle, xi_err_W - xi_ankle


def gate_timing(cfg: PlannerConfig, f_hat_hz, r_hat, xi_step_W):
    """The paper's eta gating: ``f = f_nom + eta f_hat``, ``r = r_nom + eta r_hat``.

    ``eta = 0`` while the ankle strategy suffices (``xi_step = 0``), else 1. The result is
    clipped to ``[f_min_hz, f_max_hz]`` and ``[r_ss_min, r_ss_max]``.

    Args:
      cfg: planner configuration.
      f_hat_hz: [] frequency correction [Hz].
      r_hat: [] single-support ratio correction.
      xi_step_W: [2] step part of the DCM error [m].

    Returns:
      (f_hz [], r_ss [], eta []).
    """
    eta = jnp.any(jnp.abs(xi_step_W) > 0.0).astype(jnp.result_type(f_hat_hz, float))
    f = jnp.clip(cfg.f_nom_hz + eta * f_hat_hz, cfg.f_min_hz, cfg.f_max_hz)
    r = jnp.clip(cfg.r_ss_nom + eta * r_hat, cfg.r_ss_min, cfg.r_ss_max)
    return f, r, eta


# ----------------------------------------------------------------------------------------------
# state and tick
# ----------------------------------------------------------------------------------------------
def init_state(cfg: PlannerConfig, p_left_W, p_right_W, *, yaw_rad=0.0, swing_left=False,
               dtype=jnp.float32) -> PlannerState:
    """Planner state at the start of a double support, both feet on the ground.

    The first SS swings ``swing_left``'s foot, so the other foot is the (leading) stance foot and
    the current VRP starts midway between the feet.

    Args:
      cfg: planner configuration.
      p_left_W, p_right_W: [2] sole centres [m].
      yaw_rad: [] heading [rad].
      swing_left: the left foot swings first.
      dtype: floating dtype of the state.

    Returns:
      PlannerState.
    """
    pl = jnp.asarray(p_left_W, dtype)[:2]
    pr = jnp.asarray(p_right_W, dtype)[:2]
    swing_left = jnp.asarray(swing_left)
    p_st = jnp.where(swing_left, pr, pl)
    p_tr = jnp.where(swing_left, pl, pr)
    _, T_ds = phase_durations(cfg.f_nom_hz, cfg.r_ss_nom)
    K = cfg.n_preview_steps
    return PlannerState(
        t_phase_s=jnp.zeros((), dtype), T_rem_s=jnp.asarray(T_ds, dtype),
        in_ss=jnp.asarray(False), swing_left=swing_left, p_stance_W=p_st, p_trail_W=p_tr,
        v1_W=0.5 * (pl + pr), yaw_rad=jnp.asarray(yaw_rad, dtype),
        footsteps_W=jnp.tile(p_st, (K, 1)), p_line_W=0.5 * (pl + pr))


def switch_phase(cfg: PlannerConfig, state: PlannerState, switch, p_landed_W, f_hz, r_ss
                 ) -> PlannerState:
    """Apply a phase switch where ``switch`` is true (a mask, not a branch).

    SS -> DS: the swing foot lands at ``p_landed_W``, which becomes the stance (leading) foot;
    the old stance foot trails and swings next. DS -> SS: the trailing foot lifts off.

    Args:
      cfg: planner configuration.
      state: planner state.
      switch: [] bool.
      p_landed_W: [2] landing point of the swing foot (used for SS -> DS) [m].
      f_hz, r_ss: [] timing of the next phase.

    Returns:
      PlannerState.
    """
    T_ss, T_ds = phase_durations(f_hz, r_ss)
    ss = state.in_ss
    new = PlannerState(
        t_phase_s=jnp.zeros_like(state.t_phase_s),
        T_rem_s=jnp.where(ss, T_ds, T_ss).astype(state.T_rem_s.dtype),
        in_ss=~ss,
        swing_left=jnp.where(ss, ~state.swing_left, state.swing_left),
        p_stance_W=jnp.where(ss, p_landed_W, state.p_stance_W),
        p_trail_W=jnp.where(ss, state.p_stance_W, state.p_trail_W),
        v1_W=jnp.where(ss, state.p_stance_W, state.v1_W),
        yaw_rad=state.yaw_rad,
        footsteps_W=jnp.where(ss, jnp.concatenate([state.footsteps_W[1:],
                                                   state.footsteps_W[-1:]], 0),
                              state.footsteps_W),
        p_line_W=state.p_line_W)
    return jax.tree.map(lambda a, b_: jnp.where(switch, a, b_), new, state)


class StepProblem(NamedTuple):
    """Everything a tick sets up before its QP solve (see ``step_problem``)."""

    nominal: NominalPlan
    qp: StepQP
    xi1_W: jax.Array
    xi_ankle_W: jax.Array
    xi_step_W: jax.Array
    T_lo_s: jax.Array
    T_hi_s: jax.Array
    T_nom_s: jax.Array
    T_lin_s: jax.Array
    f_hz: jax.Array
    r_ss: jax.Array


def step_problem(cfg: PlannerConfig, state: PlannerState, xi_meas_W, v_ref_W, *, f_hz=None,
                 r_ss=None, theta_rad=0.0, adapt_timing: bool = True) -> StepProblem:
    """Nominal plan, ankle/step split and the step-and-timing QP of one tick (no solve).

    Arguments as ``plan_tick``. Exposed so that tests and tools can inspect (or solve with
    another solver) exactly the QP a tick builds.
    """
    check_range("f_hz", f_hz, 0.0, math.inf, lo_open=True, unit="Hz")
    check_range("r_ss", r_ss, 0.0, 1.0, lo_open=True, hi_open=True)
    check_range("theta_rad", theta_rad, -math.pi / 2 - 1e-12, math.pi / 2 + 1e-12, unit="rad")
    dtype = state.p_stance_W.dtype
    f = jnp.clip(jnp.asarray(cfg.f_nom_hz if f_hz is None else f_hz, dtype), cfg.f_min_hz,
                 cfg.f_max_hz)
    r = jnp.clip(jnp.asarray(cfg.r_ss_nom if r_ss is None else r_ss, dtype), cfg.r_ss_min,
                 cfg.r_ss_max)
    theta = jnp.clip(jnp.asarray(theta_rad, dtype), -jnp.pi / 2, jnp.pi / 2)
    xi_meas = jnp.asarray(xi_meas_W, dtype)[:2]
    v_ref_W = jnp.asarray(v_ref_W, dtype)[:2]
    T_ss, T_ds = phase_durations(f, r)
    T_lo, T_hi, T_nom = timing_window(cfg, state, T_ss, T_ds)
    T_cur = jnp.clip(state.T_rem_s, T_lo, T_hi) if adapt_timing else T_nom
    nom = nominal_plan(cfg, state, v_ref_W, f, r, T_cur)
    xi_ankle, xi_step = split_dcm_error(cfg, xi_meas - nom.xi_W[0], state.yaw_rad,
                                        jnp.sum(nom.T_phases_s))
    xi1 = nom.xi_W[0] + xi_step
    qp = build_step_qp(cfg, state, nom, xi1, theta, T_lo_s=T_lo, T_hi_s=T_hi, T_nom_s=T_nom,
                       T_lin_s=T_cur, adapt_timing=adapt_timing, T_fixed_s=T_cur)
    return StepProblem(nom, qp, xi1, xi_ankle, xi_step, T_lo, T_hi, T_nom, T_cur, f, r)


def plan_tick(cfg: PlannerConfig, state: PlannerState, xi_meas_W, v_ref_W, *, f_hz=None,
              r_ss=None, theta_rad=0.0, adapt_timing: bool = True, advance: bool = True
              ) -> tuple[PlannerState, PlanRefs]:
    """One planner tick at ``1 / dt_s``: the single documented entry point.

    Baseline mode (the paper's model-based method): ``adapt_timing=True``, ``theta_rad=0`` and
    ``f_hz = r_ss = None`` (nominal). RL mode: ``adapt_timing=False`` with the policy's
    ``f_hz, r_ss, theta_rad`` (apply ``gate_timing`` first for the paper's eta gating).

    Args:
      cfg: static planner configuration.
      state: planner state.
      xi_meas_W: [2] or [3] measured DCM [m] (only x, y are planned).
      v_ref_W: [2] reference walking velocity [m/s].
      f_hz: [] step frequency [Hz], in (0, inf); None = ``cfg.f_nom_hz``. Traced values are
        clipped to ``[f_min_hz, f_max_hz]``.
      r_ss: [] single-support ratio in (0, 1); None = ``cfg.r_ss_nom``. Clipped likewise.
      theta_rad: [] region rotation in [-pi/2, pi/2] [rad]; clipped likewise.
      adapt_timing: static; the QP's timing term on (baseline) or pinned (RL).
      advance: static; advance time by ``dt_s`` and switch phases at the planned time. A
        controller that switches on touchdown passes False and calls ``advance_phase``.

    Returns:
      (new PlannerState, PlanRefs).

    Raises:
      ValueError: for static ``f_hz <= 0``, ``r_ss`` outside (0, 1) or ``|theta_rad| > pi/2``.
    """
    prob = step_problem(cfg, state, xi_meas_W, v_ref_W, f_hz=f_hz, r_ss=r_ss,
                        theta_rad=theta_rad, adapt_timing=adapt_timing)
    dtype = state.p_stance_W.dtype
    b = cfg.b_s
    nom, qp, xi1, f, r = prob.nominal, prob.qp, prob.xi1_W, prob.f_hz, prob.r_ss
    T_lo, T_hi, T_cur = prob.T_lo_s, prob.T_hi_s, prob.T_lin_s
    res = qp_jax.solve_qp(qp.H, qp.g, qp.lb, qp.ub, qp.A, qp.l, qp.u,
                          **dataclasses.asdict(cfg.solver))
    x = jnp.where(res.converged, res.x, qp.x_nom)
    tau = x[0]
    T_star = jnp.where(state.in_ss, step_time_from_gamma(tau, b), tau)
    T_star = jnp.clip(T_star, T_lo, T_hi) if adapt_timing else T_cur
    footsteps = (qp.u0_W + qp.M @ x[1:]).reshape(-1, 2)

    # exact DCM waypoints of the adapted plan
    slots = jnp.concatenate([nom.slots_W[:2], footsteps], 0)
    v_W = nom.selection @ slots
    T_phases = nom.T_phases_s.at[0].set(T_star)
    xi_wp = forward_recursion(v_W, T_phases, xi1, b)

    t_s = jnp.minimum(jnp.asarray(cfg.dt_s, dtype), T_star)
    v_next, xi_next = next_sample_references(v_W[0], v_W[1], xi1, T_star, t_s, b)
    dz = jnp.asarray([cfg.com_height_m], dtype)
    refs = PlanRefs(
        v_ref_W=jnp.concatenate([v_next, dz]), xi_ref_W=jnp.concatenate([xi_next, dz]),
        xi1_W=xi1, xi1_des_W=nom.xi_W[0], xi_ankle_W=prob.xi_ankle_W, xi_step_W=prob.xi_step_W,
        footsteps_W=footsteps, footsteps_nom_W=nom.footsteps_W, xi_end_W=xi_wp[-1],
        xi_end_des_W=nom.xi_end_W, xi_waypoints_W=xi_wp, T_rem_s=T_star, T_rem_nom_s=prob.T_nom_s,
        qp_status=res.status)

    new_state = state.replace(footsteps_W=footsteps, T_rem_s=T_star)
    if advance:
        new_state, _ = advance_phase(cfg, state, new_state, refs, v_ref_W, f, r, footsteps[0])
    return new_state, refs


def advance_phase(cfg: PlannerConfig, state: PlannerState, planned: PlannerState,
                  refs: PlanRefs, v_ref_W, f_hz, r_ss, p_landed_W, *, touchdown=False,
                  p_liftoff_W=None) -> tuple[PlannerState, jax.Array]:
    """Advance one sample after a tick and switch phase where due (masks, no branches).

    Time advances by ``dt_s`` (``T_rem = T* - dt``), the current VRP moves to the tick's
    reference and the walking line moves with ``v_ref``. The phase switches when ``T_rem``
    runs out or, in single support, where ``touchdown`` is true (a controller that senses
    contacts passes it); the landing point is ``p_landed_W`` and, at a DS -> SS switch, the
    lift-off point is ``p_liftoff_W`` (default: the trailing foot already in the state).

    Args:
      cfg: planner configuration.
      state: the state the tick started from.
      planned: the state ``plan_tick(..., advance=False)`` returned.
      refs: that tick's PlanRefs.
      v_ref_W: [2] reference walking velocity [m/s].
      f_hz, r_ss: [] timing of the next phase.
      p_landed_W: [2] where the swing foot lands at an SS -> DS switch [m].
      touchdown: [] bool, early SS -> DS switch.
      p_liftoff_W: [2] or None, measured trailing foot at a DS -> SS switch [m].

    Returns:
      (new PlannerState, switched [] bool).
    """
    dtype = state.p_stance_W.dtype
    adv = planned.replace(t_phase_s=state.t_phase_s + cfg.dt_s,
                          T_rem_s=refs.T_rem_s - cfg.dt_s, v1_W=refs.v_ref_W[:2],
                          p_line_W=state.p_line_W + cfg.dt_s * jnp.asarray(v_ref_W, dtype)[:2])
    switch = (adv.T_rem_s <= 0.5 * cfg.dt_s) | (state.in_ss & touchdown)
    if p_liftoff_W is not None:
        adv = adv.replace(p_trail_W=jnp.where(switch & ~state.in_ss, p_liftoff_W,
                                              adv.p_trail_W))
    return switch_phase(cfg, adv, switch, p_landed_W, f_hz, r_ss), switch
