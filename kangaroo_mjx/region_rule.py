"""A model-based rule for the region angle: turn footstep 1's region toward the capture point.

The baseline keeps theta = 0, so after a push toward the stance foot's side, or a strong push
forward, the capture point lies outside the footstep region (``docs/benchmarks.md``, "Why the
baseline falls"). ``CaptureRegionRule`` sets theta from the policy observation
(``envs.push_recovery.OBS_NAMES``) alone, so it acts through the same ``policy.PolicyDriver``
and the same tools as a trained policy, and it is the teacher that ``training.imitation``
fits the PPO actor to before PPO.

In the heading frame, relative to the stance foot, with ``b = sqrt(z_c / g)``:

    d = (c + b v) exp(T / b)        the DCM at the end of the phase (linear inverted pendulum)

with c the CoM and v the base velocity (horizontal, observed), T the remaining time
``T_rem`` of a single support, or ``T_rem + r_nom / f_nom`` in double support (the single
support still to come). The region of footstep 1 is the box ``x in [x_min, x_max]``,
``y in s [y_in, y_out]`` (``s`` = +1 for a left swing foot, -1 for a right one; the planner's
``region_bounds``), turned by theta about the stance foot. The rule takes the angle of a grid
over ``[-theta_limit, theta_limit]`` (at most the action's ``theta_max``) that minimises

    dist(R(-theta) d, box) + w_theta |theta|          [m, with w_theta in m/rad]

so theta = 0 whenever the unturned box holds d, and otherwise the smallest turn that brings
the box closest to it. With a keep-out (``keep_out_x_m``, ``keep_out_y_m``), a turn is left
out when the point of its box nearest d (where the step QP will roughly place footstep 1)
lies in the rectangle ``|x| < keep_out_x``, ``s y < keep_out_y`` about the stance foot: a
cross-over target so close ahead of or behind the stance foot that the swing leg meets the
stance leg on its way there. theta = 0 is always allowed. With ``hold_T_rem_s`` > 0, once a
single support has less than that left the rule keeps the previous action's theta (the
observation's ``prev_theta``): footstep 1 no longer jumps to the other side of the stance foot
while the swing foot is on its way.

With a path keep-out (``path_clear_x_m``, ``path_clear_y_m``), a turn is left out when the
straight segment from the swing sole (observed, ``swing_x_H``, ``swing_y_H``) to that turn's
nearest box point passes through the rectangle ``|x| < path_clear_x``, ``|y| < path_clear_y``
about the stance foot: the swing foot would have to go through the stance foot to get there.
The feet's collision shapes (ankle caps of radius 0.035 m along 0.16 m, soles 0.21 x 0.09 m)
touch when the two feet's centres lie closer than 0.23 m fore and aft and 0.09 m sideways at
once, so a rectangle about that size leaves the turns whose target a swing can reach by
passing ahead of or behind the stance foot: a step across behind it while the swing foot is
still behind, or across ahead once it is ahead. This is the paper's condition for turning the
region ("only when a collision-free path exists to the swing foot target"), taken from the
geometry instead of learnt; theta = 0 is always allowed.

The action's f and r stay nominal (0): through the ``parametrised_qp`` controller mode the
step QP's model-based timing adaptation stays on.
"""

from __future__ import annotations

import hashlib
import json
import math
import pathlib

import jax.numpy as jnp
import numpy as np
from flax import struct

from kangaroo_mjx.envs.observation_names import OBS_NAMES
from kangaroo_mjx.validation import check_int, check_range

_I = {n: i for i, n in enumerate(OBS_NAMES)}


@struct.dataclass
class RegionRuleConfig:
    """Settings of the capture-point region rule (module docstring).

    Attributes:
      n_angles: angles of the grid over [-theta_limit, theta_limit] (odd, so that 0 is on it).
      w_theta_m_per_rad: cost of turning the region [m/rad]: the distance to the capture
        point that one radian of turn must save.
      margin_m: the box is shrunk by this much on every side before the distance is taken [m]
        (a capture point just inside the unturned box's edge already turns it).
      theta_limit_rad: the grid's largest |theta| [rad], at most the action's theta_max.
        A box turned by 90 deg admits footsteps ``step_y_in_m`` (0.18 m) ahead of the stance
        foot and in line with it, less than a sole's length (0.21 m).
      keep_out_x_m: half-length of the keep-out ahead of and behind the stance foot [m]
        (module docstring); 0 = no keep-out. 1 m or more keeps every turned target on the
        swing foot's side (no cross-over).
      keep_out_y_m: lateral extent of the keep-out toward the swing foot's side [m]; a target
        at least this far to that side is never kept out.
      hold_T_rem_s: in single support with ``T_rem`` below this [s], theta is the previous
        action's (module docstring); 0 = never held. The nominal single support is
        ``r_ss_nom / f_nom`` = 0.5 s.
      path_clear_x_m: half-length (fore and aft) of the rectangle about the stance foot that a
        turn's straight swing path must not cross (module docstring) [m]; 0 = no path check.
        The default, 0.25 x 0.10 m, is the default policy's teacher: about the 0.23 x 0.09 m
        within which the feet's collision shapes touch.
      path_clear_y_m: its half-width (sideways) [m].
    """

    n_angles: int = struct.field(pytree_node=False, default=25)
    w_theta_m_per_rad: float = struct.field(pytree_node=False, default=0.1)
    margin_m: float = struct.field(pytree_node=False, default=0.0)
    theta_limit_rad: float = struct.field(pytree_node=False, default=math.pi / 2)
    keep_out_x_m: float = struct.field(pytree_node=False, default=0.0)
    keep_out_y_m: float = struct.field(pytree_node=False, default=0.15)
    hold_T_rem_s: float = struct.field(pytree_node=False, default=0.0)
    path_clear_x_m: float = struct.field(pytree_node=False, default=0.25)
    path_clear_y_m: float = struct.field(pytree_node=False, default=0.10)

    def __post_init__(self):
        check_int("n_angles", self.n_angles, 3, 1001)
        if self.n_angles % 2 == 0:
            raise ValueError(f"n_angles must be odd (0 on the grid), got {self.n_angles}")
        # > 0: the turn cost breaks ties toward theta = 0 (argmin takes the first minimum)
        check_range("w_theta_m_per_rad", self.w_theta_m_per_rad, 0.0, 10.0, lo_open=True,
                    unit="m/rad")
        check_range("margin_m", self.margin_m, 0.0, 0.1, unit="m")
        check_range("theta_limit_rad", self.theta_limit_rad, 0.0, math.pi / 2, lo_open=True,
                    unit="rad")
        check_range("keep_out_x_m", self.keep_out_x_m, 0.0, 2.0, unit="m")
        check_range("keep_out_y_m", self.keep_out_y_m, -0.5, 0.5, unit="m")
        check_range("hold_T_rem_s", self.hold_T_rem_s, 0.0, 2.0, unit="s")
        check_range("path_clear_x_m", self.path_clear_x_m, 0.0, 1.0, unit="m")
        check_range("path_clear_y_m", self.path_clear_y_m, 0.0, 0.5, lo_open=True, unit="m")


def segment_crosses_box(p0, p1, half_x, half_y):
    """Whether the straight segment p0 -> p1 passes through the open rectangle
    ``|x| < half_x``, ``|y| < half_y`` (slab clipping).

    Args:
      p0, p1: [..., 2] end points [m] (broadcast against each other).
      half_x, half_y: the rectangle's half-sizes [m] (> 0).

    Returns:
      [...] bool.
    """
    p0, p1 = jnp.broadcast_arrays(jnp.asarray(p0), jnp.asarray(p1))
    t_lo = jnp.zeros(p0.shape[:-1], p0.dtype)
    t_hi = jnp.ones(p0.shape[:-1], p0.dtype)
    for k, h in ((0, half_x), (1, half_y)):
        a, d = p0[..., k], p1[..., k] - p0[..., k]
        flat = jnp.abs(d) < 1e-9
        d_safe = jnp.where(flat, 1.0, d)
        t1, t2 = (-h - a) / d_safe, (h - a) / d_safe
        inside = jnp.abs(a) < h  # a segment parallel to the slab: all or nothing
        lo = jnp.where(flat, jnp.where(inside, -jnp.inf, jnp.inf), jnp.minimum(t1, t2))
        hi = jnp.where(flat, jnp.where(inside, jnp.inf, -jnp.inf), jnp.maximum(t1, t2))
        t_lo, t_hi = jnp.maximum(t_lo, lo), jnp.minimum(t_hi, hi)
    return t_lo < t_hi


def rule_theta(obs, *, planner_cfg, theta_max_rad: float, cfg: RegionRuleConfig):
    """The rule's region angle [rad] for observations ``[..., 25]`` (``OBS_NAMES``).

    Args:
      obs: [..., 25] observations.
      planner_cfg: the ``planner_jax.PlannerConfig`` of the controller (b, region, timing).
      theta_max_rad: the largest |theta| [rad].
      cfg: RegionRuleConfig.

    Returns:
      [...] theta [rad] in [-t, t], t = min(theta_max_rad, cfg.theta_limit_rad).
    """
    obs = jnp.asarray(obs)
    pc = planner_cfg
    b = pc.b_s
    s = jnp.sign(obs[..., _I["swing_left"]])
    in_ss = obs[..., _I["in_ss"]] > 0
    T = obs[..., _I["T_rem_s"]] + jnp.where(in_ss, 0.0, pc.r_ss_nom / pc.f_nom_hz)
    c = jnp.stack([obs[..., _I["com_x_H"]], obs[..., _I["com_y_H"]]], -1)
    v = jnp.stack([obs[..., _I["v_base_x_H"]], obs[..., _I["v_base_y_H"]]], -1)
    d = (c + b * v) * jnp.exp(jnp.clip(T, 0.0, 2.0) / b)[..., None]  # [..., 2]; T in [0, 2] s
    n = cfg.n_angles
    t_lim = min(theta_max_rad, cfg.theta_limit_rad)
    th = (t_lim * (jnp.arange(n) - n // 2) / (n // 2)).astype(d.dtype)  # [A], 0 exact
    ct, st = jnp.cos(th), jnp.sin(th)
    # d in each turned region's frame: R(-theta) d
    x = ct * d[..., :1] + st * d[..., 1:]                                        # [..., A]
    y = -st * d[..., :1] + ct * d[..., 1:]
    m = cfg.margin_m
    x_lo, x_hi = pc.step_x_min_m + m, pc.step_x_max_m - m
    y_in, y_out = pc.step_y_in_m + m, pc.step_y_out_m - m
    sy = s[..., None] * y                                   # the swing side's y made positive
    dx = jnp.maximum(jnp.maximum(x_lo - x, x - x_hi), 0.0)
    dy = jnp.maximum(jnp.maximum(y_in - sy, sy - y_out), 0.0)
    cost = jnp.hypot(dx, dy) + cfg.w_theta_m_per_rad * jnp.abs(th)
    # the nearest point of each turned box, back in the stance foot's heading frame
    xn = jnp.clip(x, x_lo, x_hi)
    yn = s[..., None] * jnp.clip(sy, y_in, y_out)
    px, py = ct * xn - st * yn, st * xn + ct * yn                               # [..., A]
    if cfg.keep_out_x_m > 0.0:  # static
        out = (jnp.abs(px) < cfg.keep_out_x_m) & (s[..., None] * py < cfg.keep_out_y_m)
        cost = jnp.where(out & (th != 0.0), jnp.inf, cost)
    if cfg.path_clear_x_m > 0.0:  # static
        sw = jnp.stack([obs[..., _I["swing_x_H"]], obs[..., _I["swing_y_H"]]], -1)
        hit = segment_crosses_box(sw[..., None, :], jnp.stack([px, py], -1),
                                  cfg.path_clear_x_m, cfg.path_clear_y_m)
        cost = jnp.where(hit & (th != 0.0), jnp.inf, cost)
    theta = th[jnp.argmin(cost, axis=-1)]
    if cfg.hold_T_rem_s > 0.0:  # static
        prev = jnp.clip(obs[..., _I["prev_theta"]], -1.0, 1.0) * theta_max_rad
        hold = in_ss & (obs[..., _I["T_rem_s"]] < cfg.hold_T_rem_s)
        theta = jnp.where(hold, jnp.clip(prev, -t_lim, t_lim), theta).astype(d.dtype)
    return theta


class CaptureRegionRule:
    """The rule as a policy: ``act(obs) -> [..., 3]`` with f and r nominal (0) and
    ``theta / theta_max`` (module docstring). It quacks like ``policy.Policy`` for
    ``PolicyDriver``, ``evaluate.run_trials`` and ``training.imitation``.

    Args:
      setup: a ``config.Setup``: the rule's settings (``rule``), the environment's (``env``:
        the controller mode and the action map) and the controller it acts through
        (``planner``, ``wbc``, ``controller``).
    """

    def __init__(self, setup):
        if setup.env.action_mode != "direct":
            raise ValueError(f"the capture-region rule acts with env.action_mode 'direct' (its "
                             f"action is theta itself), got {setup.env.action_mode!r}")
        self.setup = setup
        self.cfg = setup.rule
        self.env_cfg = setup.env
        self.planner_cfg = setup.planner
        self.sim_mode = setup.env.controller_mode
        self.path = pathlib.Path("rule:capture-region")
        self.config = setup.to_dict()
        self.metrics = {}

    @property
    def name(self) -> str:
        return "capture-region-rule"

    @property
    def fingerprint(self) -> str:
        text = json.dumps(self.config, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def make_sim(self, m=None, **sim_kw):
        """A ``WalkingSim`` the rule acts through (as ``Policy.make_sim``)."""
        return self.setup.sim(m=m, **sim_kw)

    def act(self, obs):
        """[..., 3] actions in [-1, 1] for observations [..., 25]."""
        obs = jnp.asarray(obs)
        th = rule_theta(obs, planner_cfg=self.planner_cfg,
                        theta_max_rad=self.env_cfg.theta_max_rad, cfg=self.cfg)
        tmax = max(self.env_cfg.theta_max_rad, 1e-9)
        zero = jnp.zeros_like(th)
        return jnp.stack([zero, zero, th / tmax], -1).astype(obs.dtype)


def theta_grid_deg(cfg: RegionRuleConfig, theta_max_rad: float = math.pi / 2) -> np.ndarray:
    """The rule's angle grid [deg] (for reports)."""
    n = cfg.n_angles
    t_lim = min(theta_max_rad, cfg.theta_limit_rad)
    return np.degrees(t_lim * (np.arange(n) - n // 2) / (n // 2))
