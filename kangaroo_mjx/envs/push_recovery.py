"""The push-recovery RL environment (paper section III-C): a policy at 50 Hz sets the step
frequency, the single-support ratio and the region angle of the model-based planner.

``PushRecoveryEnv`` is a ``brax.envs.base.Env`` (``reset(rng)``, ``step(state, action)``,
``observation_size``, ``action_size``), so Brax's wrappers and training code take it as it is;
the simulation rides in ``State.pipeline_state`` (a ``PushRecoveryState``).

One policy step is ``PushRecoveryConfig.ticks_per_step`` (20) controller ticks of 1 ms in one
``lax.scan`` (``WalkingSim.advance``: no per-tick outputs kept), the controller in
``PushRecoveryConfig.controller_mode`` (``controller.WalkingController``, the paper's eta gating
of f and r): ``parametrised``, the paper's, or ``parametrised_qp``, which keeps the QP's
model-based timing adaptation around the policy's f and r.

Action ``a`` in [-1, 1]^3 (clipped), 0 = nominal, mapped piecewise linearly so that -1 and +1
reach the planner's bounds:

    f_hat = a_0 (f_max - f_nom) for a_0 >= 0, a_0 (f_nom - f_min) else      [Hz]  (+1.4 / -0.8)
    r_hat = a_1 (r_max - r_nom) for a_1 >= 0, a_1 (r_nom - r_min) else      [-]   (+0.15 / -0.3)
    theta = a_2 theta_max, theta_max = 90 deg (the paper's range)          [rad]

and applied as ``f = f_nom + eta f_hat``, ``r = r_nom + eta r_hat`` (eta = 1 only while the step
strategy is active, paper eq. timing), theta as given. With ``action_mode = "rule_residual"``
(not in the paper) the policy's action is a correction added to that of the capture-region
rule (``region_rule``: theta turned toward the capture point, f and r nominal) before the
clip, and the rule's theta is a 26th input (``PushRecoveryEnv.applied_action``).

Observation (``OBS_NAMES``, 25 values, heading frame ``_H`` of the walking direction, relative
to the stance foot of the planner where a position is given): swing foot (+1 left, -1 right)
and phase (+1 single support, -1 double support), the paper's inputs; the DCM error to the
nominal DCM start ``xi - xi_1,d`` [m] and its step part ``xi_step`` [m]; the remaining time
``T_rem`` [s]; the planned next footstep, the swing sole and the CoM relative to the stance
foot [m]; the base linear velocity [m/s] and angular velocity (base frame) [rad/s]; the
terminal DCM error of the adapted plan ``xi_n - xi_n,d`` [m]; the previous action.

Rewards (the paper's table, ``omega exp(-lambda d)``, one function each, logged as
``reward/<term>`` in ``State.metrics``): ``freq`` 2 exp(-|f_hat|) with f_hat in Hz, ``ss``
exp(-5 |r_hat|) with r_hat a ratio, ``reg`` 0.1 exp(-2 |theta|) with theta in rad, ``dcm`` 10
exp(-||xi_n - xi_n,d||) in m, ``fall`` -200 and ``colli`` -200 on the step where the robot
falls or its legs first touch. The units are SI (Hz, -, rad, m): the paper does not state them,
and with them each lambda normalises its distance to order one over the action range (f_hat up
to 1.4 Hz, r_hat up to 0.3, theta up to 1.57 rad; the terminal DCM error is centimetres in
walking, decimetres after a strong push). Signs and weights are in the config.

The ``learn`` task (``config`` preset; docs/design.md, "The training task") changes four of
these through ``PushRecoveryConfig``: ``dcm_error="residual"`` observes and rewards the
terminal DCM error carried back to the preview's start (``dcm_end_error``) instead of the
error itself, which the preview amplifies some 600 times; ``colli_ends_episode=False`` makes
a leg contact cost once per touch without ending the episode; ``first_push_window_s`` brings
the first push within a gait cycle of the reset.

Episodes: a fall or a self-collision terminates (``done``); the 20 s limit is truncation, left
to Brax's ``EpisodeWrapper`` (``episode_length`` 1000 steps), so PPO bootstraps on timeouts. A
non-finite state counts as a fall (``WalkingSim`` freezes it) and its observation is zeroed, so
no NaN reaches the observation normaliser.

Pushes (paper section IV-A): one every ``push_period_s`` (1.5 s), for ``push_duration_s``
(0.1 s), of ``U(push_force_min_N, push_force_max_N)`` (200-400 N) in a uniformly random
direction; the first push ``U(first_push_min_s, first_push_min_s + push_period_s)`` after the
episode starts, so pushes land in every phase. Force and direction are drawn at each push from
``State.info["push_key"]``, which Brax's auto-reset keeps, so episodes differ.

A push curriculum (``push_curriculum=True``, the ``learn`` task): the pushes are sorted into
``N_CELLS`` cells, the phase quarter at the onset (``QUARTERS``: the first and second half of
double and single support) times eight 45-deg direction sectors measured from the walking
direction toward the swing side (``DIRECTIONS``: 90 deg points to the swing foot's side, 270 deg
to the stance foot's, mirrored so the left and right steps share a cell). Each cell has a force
level [N] (``State.info["push_level_N"]``, the same in every environment); a curriculum push is
``level + U(-spread, spread)`` N, and a share ``curriculum_paper_share`` of the pushes keeps the
paper's ``U(push_force_min_N, push_force_max_N)``. A push is resolved on the step where the
robot falls (failed) or where the next push starts without a fall (survived); the step reports
it in ``State.info`` (``push_resolved_cell``, ``push_resolved_ok``, ``push_resolved_paper``)
and the trainer moves each level after an iteration toward the force that the policy survives
with probability ``curriculum_target`` (``update_push_levels``), once the oldest episode has
run ``curriculum_settle_steps`` (before, the falls, resolved sooner, would outweigh the
survivals).

Resets cost nothing: ``reset`` draws an entry of a ``state_bank.StateBank`` (walking states
recorded once from the baseline controller) and the first push time.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State
from flax import struct

from kangaroo_mjx.controller import MODES, PARAMETRISED_MODES, StepParams
from kangaroo_mjx.envs.observation_names import (  # noqa: F401  (re-exported)
    ACTION_MODES,
    OBS_NAMES,
    PRIVILEGED_NAMES,
    RULE_OBS_NAMES,
    obs_names,
)
from kangaroo_mjx.envs.pushes import PUSH_POINTS, Pushes
from kangaroo_mjx.envs.state_bank import StateBank
from kangaroo_mjx.envs.walking_sim import SimState, TickLog, WalkingSim
from kangaroo_mjx.frames import rot2d
from kangaroo_mjx.region_rule import RegionRuleConfig, rule_theta
from kangaroo_mjx.validation import check_bool, check_choice, check_int, check_range

REWARD_TERMS = ("freq", "ss", "reg", "dcm", "fall", "colli")
# the curriculum's cells: phase quarter at the onset x direction sector (module docstring)
QUARTERS = ("DS1", "DS2", "SS1", "SS2")
DIRECTIONS = ("fwd", "fwd_swing", "swing", "back_swing", "back", "back_stance", "stance",
              "fwd_stance")
N_CELLS = len(QUARTERS) * len(DIRECTIONS)
CELL_NAMES = tuple(f"{q}/{d}" for q in QUARTERS for d in DIRECTIONS)
# what a step reports of the push it resolved (``State.info``; the trainer's extra fields)
RESOLVED_INFO = ("push_resolved_cell", "push_resolved_ok", "push_resolved_paper")
DCM_ERRORS = ("terminal", "residual")


@struct.dataclass
class PushRecoveryConfig:
    """Static settings of the push-recovery environment (see the module docstring).

    Attributes:
      ticks_per_step: controller ticks (1 ms) per policy step (20: a 50 Hz policy).
      episode_length: policy steps per episode (1000: 20 s), for Brax's EpisodeWrapper.
      v_ref_mps: forward reference speed [m/s].
      push_force_min_N, push_force_max_N: push force range [N].
      push_duration_s: duration of each push [s].
      push_point: where a push's line of action passes (``pushes.PUSH_POINTS``; the
        simulations of a ``config.Setup`` take it, ``SimConfig.push_point``).
      push_period_s: time between push onsets [s].
      first_push_min_s: earliest first push after the episode start [s].
      theta_max_rad: |theta| at |a_2| = 1 [rad].
      w_freq, lam_freq, w_ss, lam_ss, w_reg, lam_reg, w_dcm, lam_dcm: omega and lambda of the
        exponential rewards.
      fall_penalty, colli_penalty: the fall and self-collision penalties (subtracted).
      dcm_error: what ``xi_end_err_*`` observes and ``R_dcm`` rewards: ``"terminal"`` (the
        paper's ``xi_n - xi_n,d`` [m], amplified about ``exp(T_preview / b)``, some 600 times,
        over the preview) or ``"residual"``, the same error carried back to the preview's start,
        ``(xi_n - xi_n,d) exp(-(T_rem + K / f) / b)`` [m] (the part of the present DCM error that
        the adapted plan does not absorb: centimetres in walking), clipped to
        ``+-dcm_residual_clip_m`` per axis.
      dcm_residual_clip_m: the clip of the residual [m].
      colli_ends_episode: a leg-to-leg contact ends the episode (True, the paper's task as first
        built) or costs ``colli_penalty`` once per touch (a policy step in contact after one
        that was not) and the episode goes on; only a fall ends it then.
      first_push_window_s: the first push comes ``U(first_push_min_s, first_push_min_s +
        first_push_window_s)`` after the reset; None: ``push_period_s``.
      push_curriculum: draw the pushes from the per-cell curriculum (module docstring)
        instead of ``U(push_force_min_N, push_force_max_N)`` alone.
      curriculum_target: the survival rate each cell's level is moved toward, in (0, 1).
      curriculum_paper_share: the share of pushes drawn from the paper's range instead.
      curriculum_force_init_N, curriculum_force_min_N, curriculum_force_max_N: a level's start
        and bounds [N].
      curriculum_spread_N: half-width of the uniform force around a cell's level [N].
      curriculum_gain_N: a level's change in one update at survival 0 or 1 [N]; it moves by
        ``gain (rate - target) / max(target, 1 - target)``, scaled down where the cell
        resolved fewer than ``curriculum_min_pushes`` pushes (none: no change).
      curriculum_min_pushes: pushes of a cell in one update for its full step.
      privileged_critic: the observation is a dict: ``"state"`` (``OBS_NAMES``, the actor's
        input) and ``"privileged_state"``, the same followed by ``PRIVILEGED_NAMES`` (the
        last push's force in the heading frame [N], the time since its onset [s, up to 3],
        the impulse still to come [N s], the time to the next push [s], the QP's footstep
        adaptation [m], the step strategy's eta, the planner QP's success, gravity's
        direction in the base frame and the base height [m]) for the critic (Brax's
        ``value_obs_key``); a policy exported from such a run acts on ``"state"`` alone.
      action_mode: ``"direct"`` (the paper's: the action is (f, r, theta) as mapped above) or
        ``"rule_residual"``: the action is added to the capture-region rule's
        (``region_rule.rule_theta`` on the 25 inputs, with the rule settings the environment
        is built with; f and r nominal) and the sum clipped to [-1, 1]; the rule's
        ``theta / theta_max`` follows the 25 inputs (``RULE_OBS_NAMES``), so that action 0 is
        the rule and PPO learns a correction of it. ``prev_*`` and the rewards read the action
        applied (the sum) in both modes.
      controller_mode: the controller mode the policy acts through
        (``controller.PARAMETRISED_MODES``): ``"parametrised_qp"`` (the default: the QP's
        model-based timing adaptation kept on around the policy's f and r, so that action 0 is
        the baseline's timing; not in the paper) or ``"parametrised"``, the paper's (the QP's
        timing term off, the policy alone sets the timing through f and r; the ``paper``
        preset of ``config``).
    """

    ticks_per_step: int = struct.field(pytree_node=False, default=20)
    episode_length: int = struct.field(pytree_node=False, default=1000)
    v_ref_mps: float = struct.field(pytree_node=False, default=0.3)
    push_force_min_N: float = struct.field(pytree_node=False, default=200.0)
    push_force_max_N: float = struct.field(pytree_node=False, default=400.0)
    push_duration_s: float = struct.field(pytree_node=False, default=0.1)
    push_point: str = struct.field(pytree_node=False, default="torso_com")
    push_period_s: float = struct.field(pytree_node=False, default=1.5)
    first_push_min_s: float = struct.field(pytree_node=False, default=0.5)
    theta_max_rad: float = struct.field(pytree_node=False, default=math.pi / 2)
    w_freq: float = struct.field(pytree_node=False, default=2.0)
    lam_freq: float = struct.field(pytree_node=False, default=1.0)
    w_ss: float = struct.field(pytree_node=False, default=1.0)
    lam_ss: float = struct.field(pytree_node=False, default=5.0)
    w_reg: float = struct.field(pytree_node=False, default=0.1)
    lam_reg: float = struct.field(pytree_node=False, default=2.0)
    w_dcm: float = struct.field(pytree_node=False, default=10.0)
    lam_dcm: float = struct.field(pytree_node=False, default=1.0)
    fall_penalty: float = struct.field(pytree_node=False, default=200.0)
    colli_penalty: float = struct.field(pytree_node=False, default=200.0)
    controller_mode: str = struct.field(pytree_node=False, default="parametrised_qp")
    dcm_error: str = struct.field(pytree_node=False, default="terminal")
    dcm_residual_clip_m: float = struct.field(pytree_node=False, default=0.5)
    colli_ends_episode: bool = struct.field(pytree_node=False, default=True)
    first_push_window_s: float | None = struct.field(pytree_node=False, default=None)
    push_curriculum: bool = struct.field(pytree_node=False, default=False)
    curriculum_target: float = struct.field(pytree_node=False, default=0.5)
    curriculum_paper_share: float = struct.field(pytree_node=False, default=0.2)
    curriculum_force_init_N: float = struct.field(pytree_node=False, default=300.0)
    curriculum_force_min_N: float = struct.field(pytree_node=False, default=100.0)
    curriculum_force_max_N: float = struct.field(pytree_node=False, default=1000.0)
    curriculum_spread_N: float = struct.field(pytree_node=False, default=50.0)
    curriculum_gain_N: float = struct.field(pytree_node=False, default=50.0)
    curriculum_min_pushes: int = struct.field(pytree_node=False, default=16)
    privileged_critic: bool = struct.field(pytree_node=False, default=False)
    action_mode: str = struct.field(pytree_node=False, default="direct")

    def __post_init__(self):
        check_choice("controller_mode", self.controller_mode, PARAMETRISED_MODES)
        check_choice("action_mode", self.action_mode, ACTION_MODES)
        check_choice("dcm_error", self.dcm_error, DCM_ERRORS)
        check_range("dcm_residual_clip_m", self.dcm_residual_clip_m, 0.0, 100.0, lo_open=True,
                    unit="m")
        check_bool("colli_ends_episode", self.colli_ends_episode)
        if self.first_push_window_s is not None:
            check_range("first_push_window_s", self.first_push_window_s, 0.0, 60.0, unit="s")
        check_choice("push_point", self.push_point, PUSH_POINTS)
        check_bool("privileged_critic", self.privileged_critic)
        check_bool("push_curriculum", self.push_curriculum)
        check_range("curriculum_target", self.curriculum_target, 0.0, 1.0, lo_open=True,
                    hi_open=True)
        check_range("curriculum_paper_share", self.curriculum_paper_share, 0.0, 1.0)
        check_range("curriculum_force_min_N", self.curriculum_force_min_N, 0.0, 5000.0,
                    unit="N")
        check_range("curriculum_force_max_N", self.curriculum_force_max_N,
                    self.curriculum_force_min_N, 5000.0, unit="N")
        check_range("curriculum_force_init_N", self.curriculum_force_init_N,
                    self.curriculum_force_min_N, self.curriculum_force_max_N, unit="N")
        check_range("curriculum_spread_N", self.curriculum_spread_N, 0.0, 5000.0, unit="N")
        check_range("curriculum_gain_N", self.curriculum_gain_N, 0.0, 5000.0, unit="N")
        check_int("curriculum_min_pushes", self.curriculum_min_pushes, 1, 10**6)
        check_int("ticks_per_step", self.ticks_per_step, 1, 1000)
        check_int("episode_length", self.episode_length, 1, 10**7)
        check_range("v_ref_mps", self.v_ref_mps, -1.0, 1.0, unit="m/s")
        check_range("push_force_min_N", self.push_force_min_N, 0.0, 5000.0, unit="N")
        check_range("push_force_max_N", self.push_force_max_N, self.push_force_min_N, 5000.0,
                    unit="N")
        check_range("push_duration_s", self.push_duration_s, 0.0, 1.0, lo_open=True, unit="s")
        check_range("push_period_s", self.push_period_s, self.push_duration_s, 60.0, unit="s")
        check_range("first_push_min_s", self.first_push_min_s, 0.0, 60.0, unit="s")
        check_range("theta_max_rad", self.theta_max_rad, 0.0, math.pi / 2, unit="rad")
        for n in ("w_freq", "lam_freq", "w_ss", "lam_ss", "w_reg", "lam_reg", "w_dcm", "lam_dcm",
                  "fall_penalty", "colli_penalty"):
            check_range(n, getattr(self, n), 0.0, math.inf)


@struct.dataclass
class PushRecoveryState:
    """The simulation an episode runs (``State.pipeline_state``).

    Attributes:
      sim: SimState of the controlled robot.
      log: TickLog sample of the last tick (what the observation is made of).
      push: Pushes with one slot: the current (or last) push.
      t_next_push_s: [] onset of the next push, on the simulation clock [s].
      prev_action: [3] the previous action.
      push_open: [] bool, the current push is not yet resolved (curriculum).
      push_cell: [] int32, its cell (``CELL_NAMES``).
      push_paper: [] bool, its force came from the paper's range.
    """

    sim: SimState
    log: TickLog
    push: Pushes
    t_next_push_s: jax.Array
    prev_action: jax.Array
    push_open: jax.Array
    push_cell: jax.Array
    push_paper: jax.Array


# ---------------------------------------------------------------------------- reward terms
def reward_freq(cfg: PushRecoveryConfig, f_hat_hz):
    """R_freq = w exp(-lambda |f_hat|), f_hat [Hz]."""
    return cfg.w_freq * jnp.exp(-cfg.lam_freq * jnp.abs(f_hat_hz))


def reward_ss(cfg: PushRecoveryConfig, r_hat):
    """R_ss = w exp(-lambda |r_hat|), r_hat a ratio."""
    return cfg.w_ss * jnp.exp(-cfg.lam_ss * jnp.abs(r_hat))


def reward_reg(cfg: PushRecoveryConfig, theta_rad):
    """R_reg = w exp(-lambda |theta|), theta [rad]."""
    return cfg.w_reg * jnp.exp(-cfg.lam_reg * jnp.abs(theta_rad))


def reward_dcm(cfg: PushRecoveryConfig, dcm_err_W):
    """R_dcm = w exp(-lambda ||e||), e [2] the DCM error of ``dcm_error`` [m]
    (``dcm_end_error``)."""
    return cfg.w_dcm * jnp.exp(-cfg.lam_dcm * jnp.linalg.norm(dcm_err_W, axis=-1))


def dcm_end_error(cfg: PushRecoveryConfig, log: TickLog, b_s: float, n_preview: int):
    """[2] the terminal DCM error of ``cfg.dcm_error`` (world axes) [m]: ``xi_n - xi_n,d``, or
    its residual ``(xi_n - xi_n,d) exp(-(T_rem + K / f) / b)`` clipped per axis.

    Args:
      log: the tick's log sample (``xi_end_W``, ``xi_end_des_W``, ``T_rem_s``, ``f_hz``).
      b_s: the pendulum's time constant sqrt(z_c / g) [s]; n_preview: K, the previewed steps.
    """
    e = log.xi_end_W - log.xi_end_des_W
    if cfg.dcm_error == "terminal":  # static
        return e
    T_h = log.T_rem_s + n_preview / jnp.maximum(log.f_hz, 1e-3)
    c = cfg.dcm_residual_clip_m
    return jnp.clip(e * jnp.exp(-T_h / b_s), -c, c)


def push_cell(dir_deg, swing_left, in_ss, second_half):
    """[] int32 cell index (``CELL_NAMES``) of a push: the quarter from the phase (``in_ss``)
    and its half, the sector of the direction (heading frame, 90 deg = left) measured toward
    the swing side (``swing_left``: the left foot swings now, or next in double support)."""
    d_rel = jnp.where(swing_left, dir_deg, -dir_deg)
    sector = jnp.mod(jnp.floor(jnp.mod(d_rel, 360.0) / 45.0 + 0.5), len(DIRECTIONS))
    quarter = 2 * jnp.asarray(in_ss, jnp.int32) + jnp.asarray(second_half, jnp.int32)
    return (quarter * len(DIRECTIONS) + sector.astype(jnp.int32)).astype(jnp.int32)


def update_push_levels(cfg: PushRecoveryConfig, levels_N, cells, ok, paper):
    """The curriculum's update after an iteration: (new levels [C] [N], curriculum pushes
    resolved per cell [C], their survival rate per cell [C] (0 where none)).

    Args:
      levels_N: [C] the cells' force levels [N].
      cells, ok, paper: [...] per step, the resolved push's cell (-1: none resolved), whether
        it survived, whether its force came from the paper's range (those do not move the
        levels).
    """
    cells = jnp.ravel(cells)
    use = (cells >= 0) & (jnp.ravel(paper) < 0.5)
    idx = jnp.where(use, cells, 0)
    w = use.astype(levels_N.dtype)
    n = jax.ops.segment_sum(w, idx, N_CELLS)
    s = jax.ops.segment_sum(w * jnp.ravel(ok).astype(levels_N.dtype), idx, N_CELLS)
    rate = s / jnp.maximum(n, 1.0)
    t = cfg.curriculum_target
    weight = jnp.minimum(n / cfg.curriculum_min_pushes, 1.0)
    step = cfg.curriculum_gain_N * weight * (rate - t) / max(t, 1.0 - t)
    new = jnp.clip(levels_N + step, cfg.curriculum_force_min_N, cfg.curriculum_force_max_N)
    return new, n, rate


def observation_size(privileged_critic: bool, action_mode: str = "direct"):
    """The actor's input size (25, ``OBS_NAMES``; 26 with ``action_mode`` ``rule_residual``:
    ``obs_names``), or with a privileged critic the sizes of the dict's entries."""
    n = len(obs_names(action_mode))
    if privileged_critic:
        return {"state": n, "privileged_state": n + len(PRIVILEGED_NAMES)}
    return n


def actor_observation(obs):
    """The actor's observation [..., 25 or 26] of an environment state's ``obs`` (the
    ``"state"`` entry where a privileged critic makes it a dict)."""
    return obs["state"] if isinstance(obs, dict) else obs


def cost_fall(fell_now):
    """1 on the step where the robot falls (the penalty's weight is in the config)."""
    return fell_now.astype(jnp.result_type(float))


def cost_colli(collided_now):
    """1 on the step where the legs first touch."""
    return collided_now.astype(jnp.result_type(float))


# ---------------------------------------------------------------------------- the environment
class PushRecoveryEnv(Env):
    """Brax environment of push recovery with learned step timing and region.

    Args:
      sim: a ``WalkingSim`` in ``cfg.controller_mode`` (``SimConfig(mode=...)``); a
        baseline-mode one runs the paper's baseline (model-based timing, theta = 0) on the same
        episodes, the action then being ignored by the controller (the rewards still read it).
      bank: walking states to start episodes from (``state_bank.record_bank`` with a baseline
        simulation of the same model); None for an environment used only for its observation
        and action map (``policy.PolicyDriver``), whose ``reset`` then raises.
      cfg: PushRecoveryConfig.
      rule_cfg: the capture-region rule's settings (``region_rule.RegionRuleConfig``, a
        ``config.Setup``'s ``rule``) that ``cfg.action_mode = "rule_residual"`` acts around;
        None: the class's defaults.
    """

    def __init__(self, sim: WalkingSim, bank: StateBank | None,
                 cfg: PushRecoveryConfig | None = None,
                 rule_cfg: RegionRuleConfig | None = None):
        if sim.cfg.mode not in MODES:
            raise ValueError(f"PushRecoveryEnv needs a simulation in one of the modes {MODES}, "
                             f"got mode {sim.cfg.mode!r}")
        self.sim = sim
        self.bank = bank
        self.cfg = cfg or PushRecoveryConfig()
        pc = sim.ctl.planner_cfg
        self._f = (pc.f_nom_hz, pc.f_min_hz, pc.f_max_hz)
        self._r = (pc.r_ss_nom, pc.r_ss_min, pc.r_ss_max)
        self.sole_site_ids = tuple(int(sim.info.sole_site_ids[s]) for s in ("left", "right"))
        self._soles = jnp.asarray(self.sole_site_ids)
        self._b_s = math.sqrt(pc.com_height_m / pc.gravity_mps2)
        self._n_preview = pc.n_preview_steps
        self.rule_cfg = rule_cfg or RegionRuleConfig()
        self._residual = self.cfg.action_mode == "rule_residual"

    # ------------------------------------------------------------------ brax interface
    @property
    def curriculum_settle_steps(self) -> int:
        """Policy steps (two push periods) that the oldest episode must have run before the
        trainer moves the curriculum's levels: a fall resolves its push within about a second,
        a survival only when the next push starts, so while every episode is young (a fresh
        start or a compact resume) the resolved pushes are mostly falls."""
        return math.ceil(2 * self.cfg.push_period_s / (self.cfg.ticks_per_step * self.sim.dt_s))

    @property
    def observation_size(self):
        """``observation_size(cfg.privileged_critic, cfg.action_mode)``."""
        return observation_size(self.cfg.privileged_critic, self.cfg.action_mode)

    @property
    def action_size(self) -> int:
        return 3

    @property
    def backend(self) -> str:
        return "mjx"

    def reset(self, rng) -> State:
        """An episode from a bank entry, the first push at a random time after it."""
        if self.bank is None:
            raise ValueError("PushRecoveryEnv.reset needs a state bank (bank=None was given)")
        k_bank, k_first, k_push = jax.random.split(rng, 3)
        sim_state, log = self.bank.sample(k_bank)
        dtype = log.t_s.dtype
        t0 = sim_state.ctl.t_s
        window = (self.cfg.push_period_s if self.cfg.first_push_window_s is None
                  else self.cfg.first_push_window_s)
        t_first = t0 + self.cfg.first_push_min_s + window * jax.random.uniform(
            k_first, (), dtype)
        ps = PushRecoveryState(
            sim=sim_state, log=log, push=Pushes(*(jnp.zeros((1,), dtype) for _ in range(3))),
            t_next_push_s=t_first, prev_action=jnp.zeros(3, dtype),
            push_open=jnp.zeros((), bool), push_cell=jnp.zeros((), jnp.int32),
            push_paper=jnp.zeros((), bool))
        zero = jnp.zeros((), dtype)
        metrics = {f"reward/{k}": zero for k in REWARD_TERMS}
        metrics.update(fell=zero, self_collision=zero, pushes=zero)
        info = {"push_key": k_push}
        if self.cfg.push_curriculum:  # static
            info.update(push_level_N=jnp.full((N_CELLS,), self.cfg.curriculum_force_init_N,
                                              dtype),
                        push_resolved_cell=-jnp.ones((), jnp.int32), push_resolved_ok=zero,
                        push_resolved_paper=zero)
        return State(pipeline_state=ps, obs=self._obs_out(ps, self.observation(ps)),
                     reward=zero, done=zero, metrics=metrics, info=info)

    def step(self, state: State, action) -> State:
        """One policy step: the action's step parameters for ``ticks_per_step`` ticks."""
        cfg = self.cfg
        ps = state.pipeline_state
        dtype = ps.log.t_s.dtype
        a = self.applied_action(action, actor_observation(state.obs))
        f_hat, r_hat, theta = self.action_to_step(a)
        key, k_push = jax.random.split(state.info["push_key"])
        push, t_next, new_push, cell, paper = self._next_push(
            ps, k_push, state.info.get("push_level_N"))
        params = self.step_params(a)
        v_ref = jnp.asarray([cfg.v_ref_mps, 0.0], dtype)
        sim_in = ps.sim
        if not cfg.colli_ends_episode:  # static: the latch then holds one policy step's touch
            sim_in = sim_in.replace(self_collision=jnp.zeros_like(sim_in.self_collision))
        sim_new, log = self.sim.advance(sim_in, cfg.ticks_per_step, v_ref, push, params)
        fell_now = sim_new.fell & ~ps.sim.fell
        # a touch starts where the last step had none (the episode's first, where one ends it)
        coll_now = sim_new.self_collision & ~ps.sim.self_collision
        terms = dict(freq=reward_freq(cfg, f_hat), ss=reward_ss(cfg, r_hat),
                     reg=reward_reg(cfg, theta),
                     dcm=reward_dcm(cfg, dcm_end_error(cfg, log, self._b_s, self._n_preview)),
                     fall=-cfg.fall_penalty * cost_fall(fell_now),
                     colli=-cfg.colli_penalty * cost_colli(coll_now))
        # the open push is resolved by a fall, or survived where the next one starts
        resolved = ps.push_open & (fell_now | new_push)
        ps_new = PushRecoveryState(
            sim=sim_new, log=log, push=push, t_next_push_s=t_next, prev_action=a,
            push_open=jnp.where(new_push, ~sim_new.fell, ps.push_open & ~fell_now),
            push_cell=jnp.where(new_push, cell, ps.push_cell),
            push_paper=jnp.where(new_push, paper, ps.push_paper))
        obs = self.observation(ps_new)
        ends = sim_new.fell | (sim_new.self_collision if cfg.colli_ends_episode else False)
        done = ends | ~jnp.all(jnp.isfinite(obs))
        metrics = dict(state.metrics)  # keep reset's keys (Brax's wrappers add their own)
        metrics.update({f"reward/{k}": v.astype(dtype) for k, v in terms.items()})
        # self_collision: 1 on the first step of each touch (where a touch ends the episode,
        # that step is its last)
        metrics.update(fell=sim_new.fell.astype(dtype),
                       self_collision=coll_now.astype(dtype),
                       pushes=new_push.astype(dtype))
        info = dict(state.info)
        info["push_key"] = key
        if cfg.push_curriculum:  # static
            info.update(push_resolved_cell=jnp.where(resolved, ps.push_cell, -1),
                        push_resolved_ok=(resolved & ~fell_now).astype(dtype),
                        push_resolved_paper=ps.push_paper.astype(dtype))
        obs = self._obs_out(ps_new, jnp.where(jnp.isfinite(obs), obs, 0.0))
        return state.replace(pipeline_state=ps_new, obs=obs,
                             reward=sum(terms.values()).astype(dtype), done=done.astype(dtype),
                             metrics=metrics, info=info)

    # ------------------------------------------------------------------ pieces
    def applied_action(self, action, obs):
        """[3] the action the controller gets: ``action`` clipped to [-1, 1] (``direct``), or
        the rule's action plus ``action``, clipped (``rule_residual``; the rule's theta is the
        observation's ``rule_theta``, its f and r are 0).

        Args:
          action: [3] the policy's output.
          obs: [25 or 26] the actor's observation of the state it acts in.
        """
        dtype = jnp.asarray(obs).dtype
        a = jnp.asarray(action, dtype)
        if self._residual:  # static
            a = a + jnp.zeros(3, dtype).at[2].set(obs[len(OBS_NAMES)])
        return jnp.clip(a, -1.0, 1.0)

    def action_to_step(self, a):
        """(f_hat [Hz], r_hat [-], theta [rad]) of an action in [-1, 1]^3 (module docstring)."""
        (f_nom, f_min, f_max), (r_nom, r_min, r_max) = self._f, self._r
        f_hat = jnp.where(a[0] >= 0, a[0] * (f_max - f_nom), a[0] * (f_nom - f_min))
        r_hat = jnp.where(a[1] >= 0, a[1] * (r_max - r_nom), a[1] * (r_nom - r_min))
        return f_hat, r_hat, a[2] * self.cfg.theta_max_rad

    def step_params(self, a) -> StepParams:
        """The planner's step parameters of an action in [-1, 1]^3: f = f_nom + f_hat [Hz],
        r = r_nom + r_hat, theta [rad] (the controller applies the eta gating to f and r)."""
        f_hat, r_hat, theta = self.action_to_step(a)
        return StepParams(f_hz=self._f[0] + f_hat, r_ss=self._r[0] + r_hat, theta_rad=theta)

    def _next_push(self, ps: PushRecoveryState, key, levels_N=None):
        """(the push in effect during this step, the next onset, a new push starts [], its
        cell [] and whether its force is the paper's []): a push whose onset falls before
        this step's end is drawn now (force and direction; with the curriculum, the force
        from its cell's level ``levels_N`` [C] or, for a share of them, the paper's range)."""
        cfg = self.cfg
        dtype = ps.log.t_s.dtype
        t = ps.sim.ctl.t_s
        starts = ps.t_next_push_s < t + cfg.ticks_per_step * self.sim.dt_s - 1e-9
        k_f, k_d = jax.random.split(key)
        force = jax.random.uniform(k_f, (), dtype, cfg.push_force_min_N, cfg.push_force_max_N)
        direction = jax.random.uniform(k_d, (), dtype, 0.0, 360.0)
        pl = ps.sim.ctl.planner
        second_half = pl.t_phase_s >= 0.5 * (pl.t_phase_s + ps.log.T_rem_nom_s)
        cell = push_cell(direction, pl.swing_left, pl.in_ss, second_half)
        paper = jnp.ones((), bool)
        if cfg.push_curriculum:  # static
            k_share, k_level = jax.random.split(jax.random.fold_in(key, 1))
            paper = jax.random.uniform(k_share, (), dtype) < cfg.curriculum_paper_share
            level = levels_N[cell] + cfg.curriculum_spread_N * jax.random.uniform(
                k_level, (), dtype, -1.0, 1.0)
            level = jnp.clip(level, cfg.curriculum_force_min_N, cfg.curriculum_force_max_N)
            force = jnp.where(paper, force, level)
        new = Pushes(force_N=force[None], dir_deg=direction[None],
                     t_onset_s=ps.t_next_push_s[None].astype(dtype))
        push = jax.tree.map(lambda n, o: jnp.where(starts, n, o), new, ps.push)
        t_next = jnp.where(starts, ps.t_next_push_s + cfg.push_period_s, ps.t_next_push_s)
        return push, t_next, starts, cell, paper

    def _obs_out(self, ps: PushRecoveryState, obs):
        """The state's observation as Brax sees it: ``obs`` [25], or the dict of
        ``privileged_critic`` (non-finite privileged values zeroed)."""
        if not self.cfg.privileged_critic:  # static
            return obs
        priv = self.privileged(ps)
        priv = jnp.where(jnp.isfinite(priv), priv, 0.0)
        return {"state": obs, "privileged_state": jnp.concatenate([obs, priv])}

    def privileged(self, ps: PushRecoveryState):
        """[13] the critic's extra inputs (``PRIVILEGED_NAMES``) of a state."""
        cfg = self.cfg
        dtype = ps.log.t_s.dtype
        pl, log = ps.sim.ctl.planner, ps.log
        R = rot2d(pl.yaw_rad).astype(dtype)
        t = ps.sim.ctl.t_s
        started = ps.push.force_N[0] > 0
        rel = jnp.radians(ps.push.dir_deg[0])
        f_H = jnp.where(started, ps.push.force_N[0], 0.0) * jnp.stack([jnp.cos(rel),
                                                                     jnp.sin(rel)])
        since = jnp.where(started, jnp.clip(t - ps.push.t_onset_s[0], 0.0, 3.0), 3.0)
        left = jnp.clip(ps.push.t_onset_s[0] + cfg.push_duration_s - t, 0.0,
                        cfg.push_duration_s)
        # gravity's direction in the base frame: R_WB^T (0, 0, -1), minus R_WB's last row
        g_B = -jnp.reshape(ps.sim.data.xmat[self.sim.base_body], (3, 3))[2]
        return jnp.concatenate([
            f_H, jnp.stack([since, jnp.where(started, ps.push.force_N[0] * left, 0.0),
                            ps.t_next_push_s - t]),
            R.T @ (log.footstep_W - log.footstep_nom_W),
            jnp.stack([log.eta, log.qp_ok.astype(dtype)]).astype(dtype), g_B.astype(dtype),
            ps.sim.data.qpos[2:3]]).astype(dtype)

    def observation(self, ps: PushRecoveryState):
        """[25 or 26] observation (``obs_names(cfg.action_mode)``) of a state."""
        return self.observe(ps.sim, ps.log, ps.prev_action)

    def observe(self, sim: SimState, log: TickLog, prev_action):
        """[25 or 26] observation (``obs_names(cfg.action_mode)``) of a simulation state, the
        log sample of its last tick and the previous action [3]."""
        return self.observe_arrays(sim.ctl.planner, sim.data.site_xpos[self._soles],
                                   sim.data.qvel, log, prev_action)

    def observe_arrays(self, planner, soles_W, qvel, log: TickLog, prev_action):
        """[25 or 26] observation from the planner state, the world positions of the left and right
        sole sites [2, 3] [m], the generalised velocity [nv], the last tick's log sample and
        the previous action [3] (the plain-MuJoCo loop calls this with MuJoCo's arrays)."""
        dtype = log.t_s.dtype
        R = rot2d(planner.yaw_rad).astype(dtype)

        def h(v_W):  # horizontal world vector -> heading frame
            return R.T @ v_W

        p_st = planner.p_stance_W
        soles = jnp.asarray(soles_W, dtype)
        qvel = jnp.asarray(qvel, dtype)
        p_swing = jnp.where(planner.swing_left, soles[0, :2], soles[1, :2])
        v_base = qvel[:3]
        sign = jnp.where(planner.swing_left, 1.0, -1.0).astype(dtype)
        phase = jnp.where(planner.in_ss, 1.0, -1.0).astype(dtype)
        obs = jnp.concatenate([
            jnp.stack([sign, phase]), h(log.xi_W - log.xi1_des_W), h(log.xi_step_W),
            jnp.reshape(log.T_rem_s, (1,)), h(log.footstep_W - p_st), h(p_swing - p_st),
            h(log.com_W[:2] - p_st), log.com_W[2:3], h(v_base[:2]), v_base[2:3], qvel[3:6],
            h(dcm_end_error(self.cfg, log, self._b_s, self._n_preview)), prev_action])
        if self._residual:  # static: the rule's theta on the 25, as an action component
            th = rule_theta(obs, planner_cfg=self.sim.ctl.planner_cfg,
                            theta_max_rad=self.cfg.theta_max_rad, cfg=self.rule_cfg)
            obs = jnp.concatenate([obs, (th / max(self.cfg.theta_max_rad, 1e-9))[None]])
        return obs.astype(dtype)
