"""Inverse-dynamics task-space whole-body controller (TSID-style), one QP per 1 ms tick.

Decision variables ``x = [qdd (nv), rho (2 feet x 4 corners x 4 edges = 32)]``: joint
accelerations and the non-negative coefficients of a 4-edge friction pyramid at each sole
corner. With forces only at the corners, along pyramid edges, friction (``mu``), unilateral
normal force and the CoP inside the foot are all the plain bound ``rho >= 0``.

Constraints:
  - the 6 floating-base rows of ``M qdd + h = S' tau + G rho`` (equality rows),
  - the torque limits: ``tau = M_a qdd + h_a - G_a rho`` within the model's effort limits
    (general rows),
  - ``0 <= rho <= rho_max`` (bounds). A foot out of contact has its generator columns zeroed
    (mask), so its coefficients carry no force; a unit linear cost holds them at zero.
  - **leg clearance** (``WBCConfig.leg_clear_m``, 0.02 m; None: no such rows), one general row per
    pair of a left-leg and a right-leg collision capsule (thigh, shank, ankle cap: 9 rows):
    with ``h = gap - leg_clear_m`` the gap between the two capsules' surfaces less the
    clearance to keep, ``h_dd >= -kp h - kd min(h_d, 0)`` (a second-order barrier: the legs
    may approach no faster than a critically damped return to the clearance allows, and are
    never braked while they part). ``h_dd`` is taken as ``n' (a_Q - a_P)`` at the closest
    points P (left) and Q (right) of the capsules' axes, held fixed on their bodies, with
    ``n`` from P to Q; the terms left out (the turning of ``n`` and the sliding of the
    closest points along the axes) are second order in the legs' relative velocity. A pair
    farther apart than ``leg_clear_act_m`` has its row off (infinite lower side).
    ``leg_clearance_rows`` builds them; ``segment_closest_points`` is the closest-point
    problem of two segments. The rows are hard: where the torque limits and the contacts
    leave no way to meet them, the QP reports it (``status``) and the torques come from its
    last iterate, as for any infeasible tick.

Tasks (weighted least squares on ``J qdd + Jdot qd = a_des``, weights and gains in
``WBCConfig``), one function each returning a ``Task`` ``(J, Jdot qd, a_des, weight)``:
``com_task`` (CoM acceleration from the commanded VRP, ``com_acceleration_from_vrp``, plus a PD
on the CoM height), ``base_task`` (base orientation), ``sole_task`` (swing sole pose along its
trajectory, or the stance sole held, ``a = -Kd v``) and ``posture_task`` (actuated joints); and
a small regularisation of ``qdd`` and ``rho``.

The model's figures (sole half-sizes, CoM height, gravity) have no defaults here: they come
from the robot model through ``controller.default_wbc_config``.

The controller takes a ``robot.DynamicsQuantities`` pytree, which ``robot.DynamicsModel``
computes from MJX data or, through the same code, from plain MuJoCo data, so it runs unchanged
on both engines. ``build_wbc_qp`` returns the QP (for cross-checks against PIQP);
``solve_wbc`` solves it with ``qp_jax.solve_qp`` (the options ``WBCConfig.solver``, with the
structured Newton solve over the joint accelerations, ``dense_head = nv``; ``polish`` adds
active-set polishing of a QP the interior point leaves unsolved) and returns torques and
contact forces.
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
from kangaroo_mjx.frames import skew, so3_log_vec
from kangaroo_mjx.robot import DynamicsQuantities
from kangaroo_mjx.validation import check_range

N_CORNERS = 4
N_EDGES = 4
# the WBC QP's solver settings (``WBCConfig.solver``): the least-squares start (about a third
# fewer iterations on this QP than the middle of the bounds), no iterative refinement (it
# changed neither the iterations nor, by more than 0.003 Nm, the torques), the best iterate of
# an unsolved QP instead of its last, and on a QP that 15 interior-point iterations leave
# unsolved up to 8 active-set polishing passes (``qp_jax``). An unpushed walk converges in
# about 10 iterations (13 at most over 6 s); a pushed robot's QPs may not converge at all, and
# under ``vmap`` the while loop runs as long as the slowest lane, so 40 iterations made every
# batch with one pushed robot pay 40. On the pushed robot's unsolved QPs of
# docs/results/wbc_replay/ these settings solve 19 of 19 in float32 within 0.013 Nm of PIQP's
# torques (40 iterations alone: none, 33 Nm off), and the controlled step of pushed robots
# runs 1.6 times as fast on the CPU (docs/benchmarks.md)
WBC_SOLVER = qp_jax.SolverOptions(max_iter=15, start="lsq", refine=False, keep_best=True,
                                  polish=8)
MODEL_FIELDS = ("foot_half_length_m", "foot_half_width_m", "com_height_m", "gravity_mps2")


@struct.dataclass
class WBCConfig:
    """Static whole-body controller configuration (weights, gains, limits).

    ``MODEL_FIELDS`` (sole half-sizes [m], CoM height [m], gravity [m/s^2]) must be given: they
    are the robot model's (``controller.default_wbc_config(info)`` fills them in).
    """

    mu: float = struct.field(pytree_node=False, default=0.7)
    foot_half_length_m: float | None = struct.field(pytree_node=False, default=None)
    foot_half_width_m: float | None = struct.field(pytree_node=False, default=None)
    rho_max_N: float = struct.field(pytree_node=False, default=1000.0)
    com_height_m: float | None = struct.field(pytree_node=False, default=None)
    gravity_mps2: float | None = struct.field(pytree_node=False, default=None)
    w_com: float = struct.field(pytree_node=False, default=100.0)
    w_base: float = struct.field(pytree_node=False, default=50.0)
    w_stance: float = struct.field(pytree_node=False, default=1000.0)
    w_swing: float = struct.field(pytree_node=False, default=30.0)
    w_posture: float = struct.field(pytree_node=False, default=0.1)
    w_qdd: float = struct.field(pytree_node=False, default=1e-4)
    w_rho: float = struct.field(pytree_node=False, default=1e-5)
    kp_com_z: float = struct.field(pytree_node=False, default=100.0)
    kp_base: float = struct.field(pytree_node=False, default=300.0)
    kp_swing: float = struct.field(pytree_node=False, default=400.0)
    kd_stance: float = struct.field(pytree_node=False, default=40.0)
    kp_posture: float = struct.field(pytree_node=False, default=50.0)
    # leg clearance (module docstring): the smallest gap [m] between a left-leg and a right-leg
    # collision capsule that the QP's rows hold (None: no rows), the gap [m] below which a
    # pair's row is on, and the barrier's stiffness kp [1/s^2] (kd = 2 sqrt(kp));
    # DynamicsModel(leg_capsules=True) supplies the capsules
    leg_clear_m: float | None = struct.field(pytree_node=False, default=0.02)
    leg_clear_act_m: float = struct.field(pytree_node=False, default=0.05)
    kp_leg_clear: float = struct.field(pytree_node=False, default=400.0)
    # the QP solver's settings (``dense_head`` is set to nv at the solve)
    solver: qp_jax.SolverOptions = struct.field(pytree_node=False, default=WBC_SOLVER)

    def __post_init__(self):
        missing = [n for n in MODEL_FIELDS if getattr(self, n) is None]
        if missing:
            raise ValueError(f"WBCConfig needs the robot model's {', '.join(missing)}: build it "
                             f"with controller.default_wbc_config(robot_info)")
        if not isinstance(self.solver, qp_jax.SolverOptions):
            raise ValueError(f"solver must be a qp_jax.SolverOptions, got {self.solver!r}")
        if self.solver.dense_head is not None:
            raise ValueError("solver.dense_head is set by the WBC (nv); leave it None")
        self.solver.resolve(1, jnp.float32)  # validates, naming the option
        check_range("mu", self.mu, 0.0, 5.0, lo_open=True)
        for n in ("foot_half_length_m", "foot_half_width_m", "com_height_m"):
            check_range(n, getattr(self, n), 0.0, 5.0, lo_open=True, unit="m")
        check_range("gravity_mps2", self.gravity_mps2, 0.0, 100.0, lo_open=True, unit="m/s^2")
        check_range("rho_max_N", self.rho_max_N, 0.0, math.inf, lo_open=True, unit="N")
        for n in ("w_com", "w_base", "w_stance", "w_swing", "w_posture", "kp_com_z", "kp_base",
                  "kp_swing", "kd_stance", "kp_posture"):
            check_range(n, getattr(self, n), 0.0, math.inf)
        for n in ("w_qdd", "w_rho"):
            check_range(n, getattr(self, n), 0.0, math.inf, lo_open=True)
        if self.leg_clear_m is not None:
            check_range("leg_clear_m", self.leg_clear_m, 0.0, 0.2, unit="m")
            check_range("leg_clear_act_m", self.leg_clear_act_m, self.leg_clear_m, 0.5,
                        lo_open=True, unit="m")
        check_range("kp_leg_clear", self.kp_leg_clear, 0.0, 1e5, lo_open=True, unit="1/s^2")

    @property
    def b_s(self) -> float:
        """Time constant b = sqrt(dz / g) [s]."""
        return math.sqrt(self.com_height_m / self.gravity_mps2)


@struct.dataclass
class WBCTargets:
    """What the walking controller asks of the WBC at one tick.

    Attributes:
      v_cmd_W: [3] commanded VRP (after DCM tracking) [m].
      com_z_ref_m: [] CoM height reference [m].
      R_base_ref_W: [3, 3] base orientation reference.
      in_contact: [2] bool, (left, right) sole in contact (stance).
      p_swing_ref_W, v_swing_ref_W, a_swing_ref_W: [2, 3] sole position / velocity /
        acceleration references, used for the feet not in contact [m, m/s, m/s^2].
      q_posture: [12] posture reference of the actuated joints [rad, m].
    """

    v_cmd_W: jax.Array
    com_z_ref_m: jax.Array
    R_base_ref_W: jax.Array
    in_contact: jax.Array
    p_swing_ref_W: jax.Array
    v_swing_ref_W: jax.Array
    a_swing_ref_W: jax.Array
    q_posture: jax.Array


@struct.dataclass
class WBCQP(qp_jax.QP):
    """The WBC's QP (``qp_jax.QP``: 1/2 x'Hx + g'x, lb <= x <= ub, l <= A x <= u, A_eq x =
    b_eq) and G [nv, 32], the generalised force of the contact generators."""

    G: jax.Array


@struct.dataclass
class WBCOutput:
    """Attributes: tau [12] joint torques/forces [Nm, N]; qdd [nv]; rho [32];
    f_sole_W [2, 3] total contact force per sole [N]; status [] qp_jax status;
    iterations [] int32 interior-point iterations."""

    tau: jax.Array
    qdd: jax.Array
    rho: jax.Array
    f_sole_W: jax.Array
    status: jax.Array
    iterations: jax.Array


def pyramid_edges(mu: float) -> np.ndarray:
    """[4 edges, 3] unit edge directions of the 4-edge friction pyramid of coefficient ``mu``
    in the sole frame (+x, -x, +y, -y), float64 numpy."""
    return np.array([[mu, 0, 1], [-mu, 0, 1], [0, mu, 1], [0, -mu, 1]]) / math.sqrt(1 + mu * mu)


def generator_directions(cfg: WBCConfig, dtype=jnp.float64):
    """[4 corners, 2] corner offsets in the sole frame [m] and [4 edges, 3] unit edge
    directions of the friction pyramid in the sole frame (``pyramid_edges``)."""
    l, w = cfg.foot_half_length_m, cfg.foot_half_width_m
    corners = jnp.asarray([[l, w], [l, -w], [-l, w], [-l, -w]], dtype)
    return corners, jnp.asarray(pyramid_edges(cfg.mu), dtype)


class Task(NamedTuple):
    """One least-squares task ``weight * ||J qdd + dJqd - a_des||^2`` on the joint
    accelerations: J [k, nv], dJqd [k] (``Jdot qd``), a_des [k], weight [k]."""

    J: jax.Array
    dJqd: jax.Array
    a_des: jax.Array
    weight: jax.Array


def _pd(kp, e, v):
    """``kp e - 2 sqrt(kp) v``: a critically damped PD (kp [1/s^2])."""
    return kp * e - 2.0 * math.sqrt(kp) * v


def com_acceleration_from_vrp(com_W, v_cmd_W, b):
    """CoM acceleration that the commanded VRP asks for: ``x_dd = (x - v) / b^2`` (the paper's
    ``F = m / b^2 (x - v)``, the VRP including the CoM height, so gravity is inside).

    Args:
      com_W: [3] CoM [m]; v_cmd_W: [3] commanded VRP [m]; b: time constant [s].

    Returns:
      [3] CoM acceleration [m/s^2].
    """
    return (com_W - v_cmd_W) / b**2


def com_task(cfg: WBCConfig, dyn: DynamicsQuantities, tgt: WBCTargets) -> Task:
    """Horizontal CoM acceleration from the VRP, the CoM height held by a PD on ``com_z_ref``."""
    a_com = com_acceleration_from_vrp(dyn.com_W, tgt.v_cmd_W, cfg.b_s)
    a_com = a_com.at[2].set(_pd(cfg.kp_com_z, tgt.com_z_ref_m - dyn.com_W[2], dyn.com_vel_W[2]))
    return Task(dyn.J_com, dyn.dJqd_com, a_com, jnp.full((3,), cfg.w_com, dyn.M.dtype))


def base_task(cfg: WBCConfig, dyn: DynamicsQuantities, tgt: WBCTargets) -> Task:
    """Base orientation to ``R_base_ref_W``."""
    e_R = so3_log_vec(tgt.R_base_ref_W @ dyn.R_base_W.T)
    a = _pd(cfg.kp_base, e_R, dyn.w_base_W)
    return Task(dyn.J_base_ang, dyn.dJqd_base_ang, a, jnp.full((3,), cfg.w_base, dyn.M.dtype))


def sole_task(cfg: WBCConfig, dyn: DynamicsQuantities, tgt: WBCTargets, foot: int) -> Task:
    """Sole ``foot`` (0 left, 1 right): held (``a = -kd_stance v``, weight ``w_stance``) while in
    contact, else tracking the swing reference (position; orientation level and aligned with
    the base heading), weight ``w_swing``."""
    kd_sw = 2.0 * math.sqrt(cfg.kp_swing)
    v = dyn.v_sole_W[foot]
    e_p = tgt.p_swing_ref_W[foot] - dyn.p_sole_W[foot]
    a_lin = tgt.a_swing_ref_W[foot] + kd_sw * (tgt.v_swing_ref_W[foot] - v[:3]) \
        + cfg.kp_swing * e_p
    e_o = so3_log_vec(tgt.R_base_ref_W @ dyn.R_sole_W[foot].T)
    a_sw = jnp.concatenate([a_lin, _pd(cfg.kp_swing, e_o, v[3:])])
    stance = tgt.in_contact[foot]
    a = jnp.where(stance, -cfg.kd_stance * v, a_sw)
    w = jnp.where(stance, cfg.w_stance, cfg.w_swing)
    return Task(dyn.J_sole[foot], dyn.dJqd_sole[foot], a,
                jnp.broadcast_to(jnp.asarray(w, dyn.M.dtype), (6,)))


def posture_task(cfg: WBCConfig, dyn: DynamicsQuantities, tgt: WBCTargets) -> Task:
    """Actuated joints to ``q_posture`` (the joint rows of the identity: the free joint's 6
    dofs come first)."""
    dtype = dyn.M.dtype
    n_act, nv = dyn.q_act.shape[0], dyn.M.shape[0]
    S = jnp.zeros((n_act, nv), dtype).at[jnp.arange(n_act), nv - n_act + jnp.arange(n_act)].set(1.0)
    a = _pd(cfg.kp_posture, tgt.q_posture - dyn.q_act, dyn.qd_act)
    return Task(S, jnp.zeros(n_act, dtype), a, jnp.full((n_act,), cfg.w_posture, dtype))


def segment_closest_points(p0, p1, q0, q1):
    """Closest points of the segments ``P(s) = p0 + s (p1 - p0)`` and ``Q(t) = q0 + t (q1 -
    q0)``, s, t in [0, 1], without branches (each segment of non-zero length).

    Args:
      p0, p1, q0, q1: [3] end points [m].

    Returns:
      (s [], t []) the parameters of a closest pair (for parallel segments, one of them).
    """
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, b = d1 @ d1, d2 @ d2, d1 @ d2
    c, f = d1 @ r, d2 @ r
    denom = a * e - b * b
    parallel = denom <= 1e-9 * a * e
    s = jnp.where(parallel, 0.0, jnp.clip((b * f - c * e) / jnp.where(parallel, 1.0, denom),
                                          0.0, 1.0))
    t = (b * s + f) / e
    # t outside [0, 1]: clamp it and take the s closest to that end of Q
    s = jnp.where(t < 0.0, jnp.clip(-c / a, 0.0, 1.0),
                  jnp.where(t > 1.0, jnp.clip((b - c) / a, 0.0, 1.0), s))
    return s, jnp.clip(t, 0.0, 1.0)


def leg_clearance_rows(cfg: WBCConfig, dyn: DynamicsQuantities):
    """The leg-clearance rows (module docstring) on the joint accelerations.

    Args:
      cfg: WBC configuration (``leg_clear_m`` set).
      dyn: dynamics quantities with the leg capsules (``DynamicsModel(leg_capsules=True)``).

    Returns:
      (A [9, nv], l [9], gap_m [9]): ``A qdd >= l`` per (left capsule, right capsule) pair,
      row-major over (left, right); ``l = -inf`` for a pair farther apart than
      ``leg_clear_act_m``; ``gap_m`` the surface gaps [m].
    """
    if dyn.p_leg_W is None:
        raise ValueError("WBCConfig.leg_clear_m needs the leg capsules: build the dynamics "
                         "model as DynamicsModel(m, leg_capsules=True)")
    dtype = dyn.M.dtype
    kp = cfg.kp_leg_clear
    v_leg = jnp.einsum("...kn,n->...k", dyn.J_leg, dyn.qvel)  # [2, 3, 2, 3] end velocities

    i, j = np.divmod(np.arange(9), 3)  # the (left, right) capsule pairs, row-major

    def pair(P0, P1, Q0, Q1, JP, JQ, vP, vQ, aP, aQ, rP, rQ):
        s, t = segment_closest_points(P0, P1, Q0, Q1)
        dPQ = ((1 - t) * Q0 + t * Q1) - ((1 - s) * P0 + s * P1)  # Q - P
        J_rel = ((1 - t) * JQ[0] + t * JQ[1]) - ((1 - s) * JP[0] + s * JP[1])
        v_rel = ((1 - t) * vQ[0] + t * vQ[1]) - ((1 - s) * vP[0] + s * vP[1])
        dJqd_rel = ((1 - t) * aQ[0] + t * aQ[1]) - ((1 - s) * aP[0] + s * aP[1])
        dist = jnp.sqrt(dPQ @ dPQ + jnp.finfo(dtype).tiny)
        n = dPQ / dist
        gap = dist - rP - rQ
        h, h_d = gap - cfg.leg_clear_m, n @ v_rel
        low = -kp * h - 2.0 * math.sqrt(kp) * jnp.minimum(h_d, 0.0) - n @ dJqd_rel
        return n @ J_rel, jnp.where(gap < cfg.leg_clear_act_m, low, -jnp.inf), gap

    L, R = dyn.p_leg_W[0, i], dyn.p_leg_W[1, j]  # [9, 2 ends, 3]
    rows, lows, gaps = jax.vmap(pair)(
        L[:, 0], L[:, 1], R[:, 0], R[:, 1], dyn.J_leg[0, i], dyn.J_leg[1, j], v_leg[0, i],
        v_leg[1, j], dyn.dJqd_leg[0, i], dyn.dJqd_leg[1, j], dyn.r_leg_m[0, i], dyn.r_leg_m[1, j])
    return rows, lows.astype(dtype), gaps


def contact_generators(cfg: WBCConfig, dyn: DynamicsQuantities, in_contact):
    """[nv, 32] generalised force of each friction-pyramid generator (foot, corner, edge):
    ``J_corner' R e_k``, zeroed for a foot out of contact."""
    dtype = dyn.M.dtype
    corners, edges = generator_directions(cfg, dtype)
    corners3 = jnp.concatenate([corners, jnp.zeros((N_CORNERS, 1), dtype)], 1)  # [4, 3]
    R = dyn.R_sole_W  # [2, 3, 3]
    Jl, Ja = dyn.J_sole[:, :3], dyn.J_sole[:, 3:]  # [2, 3, nv]
    r_W = jnp.einsum("fij,cj->fci", R, corners3)  # [2, 4, 3] corner offsets, world
    # point Jacobians of the corners, J_lin - [r]x J_ang (r x w = -[w]x r): [2, 4, 3, nv]
    Jc = Jl[:, None] - jnp.einsum("fcij,fjn->fcin", jax.vmap(jax.vmap(skew))(r_W), Ja)
    e_W = jnp.einsum("fij,kj->fki", R, edges)  # [2, 4 edges, 3] pyramid edges, world
    cols = jnp.einsum("fcin,fki->nfck", Jc, e_W)  # [nv, 2, 4, 4]: (foot, corner, edge)
    cols = cols * in_contact.astype(dtype)[None, :, None, None]
    return cols.reshape(cols.shape[0], -1)


def build_wbc_qp(cfg: WBCConfig, dyn: DynamicsQuantities, tgt: WBCTargets, tau_max) -> WBCQP:
    """The whole-body QP of one tick.

    Args:
      cfg: WBC configuration.
      dyn: dynamics quantities (``robot.DynamicsModel``).
      tgt: task targets.
      tau_max: [12] effort limits of the actuated joints [Nm, N].

    Returns:
      WBCQP with n = nv + 32 variables, 12 torque rows (then, with ``cfg.leg_clear_m``, the 9
      leg-clearance rows) and 6 floating-base equality rows.
    """
    dtype = dyn.M.dtype
    nv = dyn.M.shape[0]
    G = contact_generators(cfg, dyn, tgt.in_contact)
    n_rho = G.shape[1]
    tasks = [com_task(cfg, dyn, tgt), base_task(cfg, dyn, tgt), sole_task(cfg, dyn, tgt, 0),
             sole_task(cfg, dyn, tgt, 1), posture_task(cfg, dyn, tgt)]
    Jt = jnp.concatenate([jnp.concatenate([t.J, jnp.zeros((t.J.shape[0], n_rho), dtype)], 1)
                          for t in tasks], 0)
    at = jnp.concatenate([t.a_des - t.dJqd for t in tasks], 0)
    wt = jnp.concatenate([t.weight for t in tasks], 0)
    reg = jnp.concatenate([jnp.full((nv,), cfg.w_qdd, dtype), jnp.full((n_rho,), cfg.w_rho,
                                                                        dtype)])
    H = 2.0 * (Jt.T @ (wt[:, None] * Jt) + jnp.diag(reg))
    g = -2.0 * Jt.T @ (wt * at)
    # coefficients of a foot out of contact carry no force: a linear cost puts them firmly on
    # their bound 0 (a strictly complementary optimum, instead of a degenerate one)
    off = jnp.repeat(1.0 - tgt.in_contact.astype(dtype), N_CORNERS * N_EDGES)
    g = g.at[nv:].add(off)

    lb = jnp.concatenate([jnp.full((nv,), -jnp.inf, dtype), jnp.zeros((n_rho,), dtype)])
    ub = jnp.concatenate([jnp.full((nv,), jnp.inf, dtype), jnp.full((n_rho,), cfg.rho_max_N,
                                                                     dtype)])
    A_eq = jnp.concatenate([dyn.M[:6], -G[:6]], 1)
    b_eq = -dyn.h[:6]
    A = jnp.concatenate([dyn.M[6:], -G[6:]], 1)
    tau_max = jnp.asarray(tau_max, dtype)
    l, u = -tau_max - dyn.h[6:], tau_max - dyn.h[6:]
    if cfg.leg_clear_m is not None:  # static: without it the QP has the torque rows alone
        A_c, l_c, _ = leg_clearance_rows(cfg, dyn)
        A = jnp.concatenate([A, jnp.concatenate([A_c, jnp.zeros((A_c.shape[0], n_rho), dtype)],
                                                1)], 0)
        l = jnp.concatenate([l, l_c])
        u = jnp.concatenate([u, jnp.full(l_c.shape, jnp.inf, dtype)])
    return WBCQP(H, g, lb, ub, A, l, u, A_eq, b_eq, G)


def solve_wbc_qp(cfg: WBCConfig, qp: WBCQP, active0=None) -> qp_jax.QPResult:
    """Solve a whole-body QP with the config's solver settings (``cfg.solver``, the structured
    Newton solve over the nv joint accelerations), in the dtype of ``qp``'s arrays.

    Args:
      cfg: WBC configuration.
      qp: the QP of ``build_wbc_qp`` (n = nv + 32 variables, the joint accelerations first).
      active0: None, or [2n + 2m] bool a guess of the active rows, such as the previous
        tick's ``QPResult.active``: ``qp_jax``'s warm start.
    """
    opts = dataclasses.replace(cfg.solver, dense_head=qp.G.shape[0])
    return qp_jax.solve_qp(qp.H, qp.g, qp.lb, qp.ub, qp.A, qp.l, qp.u, A_eq=qp.A_eq,
                           b_eq=qp.b_eq, active0=active0, **dataclasses.asdict(opts))


def solve_wbc(cfg: WBCConfig, dyn: DynamicsQuantities, tgt: WBCTargets, tau_max) -> WBCOutput:
    """Solve the whole-body QP and return torques (``tau = M_a qdd + h_a - G_a rho``).

    Where the QP does not report SOLVED, the torques are still finite (taken from the last
    iterate, clipped to the limits) and ``status`` says so. The matrix products of the build,
    the solve and the torques run at ``cfg.solver.matmul_precision``.
    """
    return solve_wbc_with_result(cfg, dyn, tgt, tau_max)[0]


def solve_wbc_with_result(cfg: WBCConfig, dyn: DynamicsQuantities, tgt: WBCTargets, tau_max
                          ) -> tuple[WBCOutput, qp_jax.QPResult]:
    """``solve_wbc``, also returning the QP's full result (residuals, multipliers, the active
    rows), for diagnostics."""
    with jax.default_matmul_precision(cfg.solver.matmul_precision):
        return _solve_wbc(cfg, dyn, tgt, tau_max)


def joint_torques(dyn: DynamicsQuantities, G, x, tau_max):
    """[na] joint torques of a WBC QP solution ``x = [qdd, rho]``: ``M_a qdd + h_a - G_a rho``
    (the actuated rows of the dynamics, ``G`` [nv, 32] the generators of ``build_wbc_qp``),
    clipped to the limits ``tau_max`` [na]."""
    nv = dyn.M.shape[0]
    qdd, rho = x[:nv], x[nv:]
    tau = dyn.M[6:] @ qdd + dyn.h[6:] - G[6:] @ rho
    return jnp.clip(tau, -jnp.asarray(tau_max), jnp.asarray(tau_max))


def _solve_wbc(cfg, dyn, tgt, tau_max):
    qp = build_wbc_qp(cfg, dyn, tgt, tau_max)
    nv = dyn.M.shape[0]
    res = solve_wbc_qp(cfg, qp)
    x = jnp.where(jnp.isfinite(res.x), res.x, 0.0)
    qdd, rho = x[:nv], x[nv:]
    tau = joint_torques(dyn, qp.G, x, tau_max)
    corners, edges = generator_directions(cfg, dyn.M.dtype)
    rho_f = rho.reshape(2, N_CORNERS, N_EDGES)
    f_local = jnp.einsum("fck,kj->fj", rho_f, edges)
    f_W = jnp.einsum("fij,fj->fi", dyn.R_sole_W, f_local) * tgt.in_contact[:, None]
    return WBCOutput(tau=tau, qdd=qdd, rho=rho, f_sole_W=f_W, status=res.status,
                     iterations=res.iterations), res
