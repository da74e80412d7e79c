"""Trained push-recovery policies: a folder format, and the policy in the loop of a simulation.

A policy folder (``assets/policies/<name>/``, written by ``training.export``) holds

  - ``policy.msgpack``: the observation normaliser and the actor's parameters (the leaves of
    the pytree ``(normalizer, policy_params)`` and a JSON header), ``flax.serialization``
    msgpack, written atomically;
  - ``config.json``: the resolved configuration it was made with: the sections of a
    ``config.Setup`` (planner, wbc, controller, env, rule: every field's value, so the policy
    acts through the controller it was trained on whatever the code's defaults become) and the
    training's (ppo, bank, run);
  - ``metrics.json``: what the run reached (policy steps, wall time, device, commit, date;
    a clone made by ``training.imitation`` has ``kind`` = ``imitation`` and 0 policy steps);
  - ``training_curve.png``, ``curriculum_cells.png`` (a run with a push curriculum) and a
    ``README.md``.

``Policy.load(dir)`` rebuilds Brax's PPO networks from the configuration (actor MLP, 2 x 256
in the paper's setting) and restores the parameters into them; ``Policy.act(obs)`` is the
deterministic action (the tanh of the Gaussian mean), ``[..., 25] -> [..., 3]`` in [-1, 1]
(``[..., 26]`` for a policy trained as a residual around the capture-region rule,
``env.action_mode = "rule_residual"``: ``PolicyDriver`` adds the rule's action to its own).

``PolicyDriver`` closes the loop as ``envs.push_recovery.PushRecoveryEnv.step`` does (the same
observation, action map and eta gating, 20 ticks of 1 ms per action), but with a given push
schedule (``envs.pushes.Pushes``, any number of slots) and keeping a ``TickLog`` sample every
``SimConfig.log_every`` ticks, so ``simulate`` and ``evaluate`` read an RL run as they read a
baseline one. ``Policy.make_sim`` builds the simulation a policy acts through (its controller
mode and settings: ``Policy.setup``); ``PolicyDriver`` refuses any other. A policy needs a
tick's log to observe: the first policy step of a run (20 ms) applies the nominal action 0,
then the policy acts every 20 ms.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib

import flax.serialization
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from kangaroo_mjx import config as config_lib
from kangaroo_mjx.controller import StepParams
from kangaroo_mjx.envs.push_recovery import PushRecoveryEnv, obs_names
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.walking_sim import SimState, TickLog, WalkingSim
from kangaroo_mjx.results_io import json_text, write_json_atomic

POLICY_DIR = pathlib.Path(__file__).resolve().parent.parent / "assets" / "policies"
# the policy that tools load when none is named: PPO in the paper's own mode and action (f, r,
# theta), from the near-nominal initial actor, which beats the earlier default (PPO around the
# capture-region rule), the rule and the baseline on the paper's protocol (its README)
DEFAULT_POLICY = POLICY_DIR / "ppo-parametrised-lp0"
POLICY_FILE = "policy.msgpack"
FORMAT = "kangaroo_mjx-policy-1"


# Brax's modules are imported in the functions that use them: they import MJX, whose import
# prints to stdout unless robot.py (imported through the modules above) has done it first


def _networks(obs_size: int, act_size: int, ppo_cfg: dict):
    from brax.training.agents.ppo import networks as ppo_networks

    from kangaroo_mjx.training.ppo import observation_normalizer

    # policies written before the clip existed were trained unclipped
    normalize = observation_normalizer(ppo_cfg.get("normalize_observations", True),
                                       ppo_cfg.get("obs_clip_std", 0.0))
    # a dict of sizes: the training's observation with a privileged critic (its obs keys)
    keys = (dict(policy_obs_key="state", value_obs_key="privileged_state")
            if isinstance(obs_size, dict) else {})
    return ppo_networks.make_ppo_networks(
        obs_size, act_size, preprocess_observations_fn=normalize,
        policy_hidden_layer_sizes=tuple(ppo_cfg["policy_hidden_layer_sizes"]),
        value_hidden_layer_sizes=tuple(ppo_cfg["value_hidden_layer_sizes"]), **keys)


def _template(networks, obs_size: int):
    from brax.training.acme import running_statistics, specs

    return (running_statistics.init_state(specs.Array((obs_size,), jnp.float32)),
            networks.policy_network.init(jax.random.PRNGKey(0)))


def save_policy(path, normalizer, policy_params, config: dict, metrics: dict) -> pathlib.Path:
    """Write a policy folder's ``policy.msgpack``, ``config.json`` and ``metrics.json``.

    Args:
      path: the folder (created).
      normalizer: Brax ``RunningStatisticsState`` of the observations.
      policy_params: the actor's parameters.
      config: the resolved configuration (a ``config.Setup``'s sections and ``ppo``).
      metrics: JSON-able facts of the run (steps, wall time, device, commit, ...).
    """
    path = pathlib.Path(path)
    path.mkdir(parents=True, exist_ok=True)
    leaves = [np.asarray(x) for x in jax.tree.leaves((normalizer, policy_params))]
    names = obs_names(config.get("env", {}).get("action_mode", "direct"))
    header = dict(format=FORMAT, obs_names=list(names), action_size=3)
    blob = flax.serialization.msgpack_serialize(
        {"leaves": {f"{k:06d}": x for k, x in enumerate(leaves)}, "header": json_text(header)})
    tmp = path / (POLICY_FILE + ".tmp")
    tmp.write_bytes(blob)
    os.replace(tmp, path / POLICY_FILE)
    write_json_atomic(path / "config.json", config)
    write_json_atomic(path / "metrics.json", metrics)
    return path


class Policy:
    """A trained actor: ``act(obs) -> action`` (deterministic), with its configuration.

    Attributes:
      path: the policy folder.
      config: its resolved configuration (dict).
      setup: the ``config.Setup`` it acts through (planner, WBC, controller, environment).
      env_cfg: ``setup.env``, the environment settings it was trained with.
      metrics: its ``metrics.json``.
      sim_mode: the ``SimConfig.mode`` it acts through (``env_cfg.controller_mode``).
    """

    def __init__(self, path, normalizer, params, networks, config: dict, metrics: dict):
        from brax.training.agents.ppo import networks as ppo_networks

        self.path = pathlib.Path(path)
        self.config = config
        self.metrics = metrics
        self.setup = config_lib.Setup.from_dict(
            {k: config[k] for k in config_lib.SECTIONS if k in config})
        self.env_cfg = self.setup.env
        self.sim_mode = self.env_cfg.controller_mode
        self._normalizer, self._params = normalizer, params
        self._infer = ppo_networks.make_inference_fn(networks)((normalizer, params),
                                                               deterministic=True)

    @classmethod
    def load(cls, path) -> Policy:
        """Load a policy folder.

        Raises:
          FileNotFoundError: if the folder or one of its files is missing.
          ValueError: if the file is not a policy of this format, or its arrays do not fit the
            networks of its configuration.
        """
        path = pathlib.Path(path)
        for name in (POLICY_FILE, "config.json"):
            if not (path / name).is_file():
                raise FileNotFoundError(f"--policy {path}: no {name} there (a policy folder "
                                        f"holds {POLICY_FILE}, config.json and metrics.json)")
        blob = flax.serialization.msgpack_restore((path / POLICY_FILE).read_bytes())
        header = json.loads(blob.get("header", "{}"))
        if header.get("format") != FORMAT:
            raise ValueError(f"{path / POLICY_FILE} is not a {FORMAT} file "
                             f"(format {header.get('format')!r})")
        config = json.loads((path / "config.json").read_text())
        names = obs_names(config.get("env", {}).get("action_mode", "direct"))
        if tuple(header["obs_names"]) != names:
            raise ValueError(f"{path}: the policy observes {header['obs_names']}, this "
                             f"environment gives {list(names)}")
        metrics_path = path / "metrics.json"
        metrics = json.loads(metrics_path.read_text()) if metrics_path.is_file() else {}
        networks = _networks(len(names), header["action_size"], config["ppo"])
        ref, treedef = jax.tree.flatten(_template(networks, len(names)))
        leaves = [blob["leaves"][k] for k in sorted(blob["leaves"])]
        if len(leaves) != len(ref) or any(a.shape != jnp.shape(r) for a, r in
                                          zip(leaves, ref, strict=False)):
            raise ValueError(f"{path / POLICY_FILE}: its arrays do not fit the networks of its "
                             f"config.json (hidden sizes "
                             f"{config['ppo']['policy_hidden_layer_sizes']})")
        normalizer, params = jax.tree.unflatten(
            treedef, [jnp.asarray(a, jnp.asarray(r).dtype) for a, r in
                      zip(leaves, ref, strict=True)])
        return cls(path, normalizer, params, networks, config, metrics)

    def with_setup(self, setup) -> Policy:
        """This policy acting through other controller settings (a ``config.Setup``; its
        environment's controller mode and action map included), e.g. to measure it on a
        changed controller. The folder's files are not touched."""
        new = object.__new__(Policy)
        new.__dict__.update(self.__dict__)
        new.setup, new.env_cfg, new.sim_mode = setup, setup.env, setup.env.controller_mode
        return new

    def make_sim(self, m=None, **sim_kw) -> WalkingSim:
        """A ``WalkingSim`` this policy acts through: its controller mode and settings.

        Args:
          m: MuJoCo model (default: ``robot.load_model()``).
          **sim_kw: other ``SimConfig`` fields (e.g. ``max_pushes``).
        """
        return self.setup.sim(m=m, **sim_kw)

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def fingerprint(self) -> str:
        """16 hex digits of the SHA-256 of the folder's ``policy.msgpack`` and ``config.json``:
        the same policy on any machine, wherever its folder lies."""
        h = hashlib.sha256()
        for name in (POLICY_FILE, "config.json"):
            h.update((self.path / name).read_bytes())
        return h.hexdigest()[:16]

    def act(self, obs):
        """[..., 3] deterministic action in [-1, 1] for observations [..., 25] (26 for a
        residual policy; float32 inside: the networks' parameters are float32)."""
        a, _ = self._infer(jnp.asarray(obs, jnp.float32), jax.random.PRNGKey(0))
        return a.astype(jnp.asarray(obs).dtype)


@struct.dataclass
class PolicyCarry:
    """State of a policy-driven run (leading batch axis under vmap).

    Attributes:
      sim: SimState of the robot.
      log: TickLog of the last tick (what the policy observes).
      prev_action: [3] the last action.
      started: [] bool False before the first policy step (that step applies action 0).
    """

    sim: SimState
    log: TickLog
    prev_action: jax.Array
    started: jax.Array


class PolicyDriver:
    """A ``WalkingSim`` in a parametrised mode with a policy choosing f, r and theta at 50 Hz.

    Args:
      sim: a WalkingSim in the policy's mode (``Policy.sim_mode``).
      policy: a ``Policy`` (its environment settings give the action map and the ticks per
        step).

    Raises:
      ValueError: if the simulation is not in the policy's mode or does not use its planner,
        WBC and controller settings (``Policy.make_sim`` builds one that does), or its
        ``log_every`` does not divide the policy's ticks per step.
    """

    def __init__(self, sim: WalkingSim, policy: Policy):
        if sim.cfg.mode != policy.sim_mode:
            raise ValueError(f"the policy {policy.path} acts through a {policy.sim_mode!r} "
                             f"simulation (SimConfig.mode), got {sim.cfg.mode!r}")
        su = policy.setup
        for name, mine, theirs in (("planner", sim.ctl.planner_cfg, su.planner),
                                   ("wbc", sim.ctl.wbc_cfg, su.wbc),
                                   ("controller", sim.ctl.cfg, su.controller)):
            if mine != theirs:
                raise ValueError(f"the policy {policy.path} acts through other {name} "
                                 f"settings than the simulation's (build it with "
                                 f"Policy.make_sim)")
        # the observation and the action map (and the rule a residual policy acts around)
        self.env = PushRecoveryEnv(sim, None, policy.env_cfg, policy.setup.rule)
        self.sim = sim
        self.policy = policy
        self.ticks = policy.env_cfg.ticks_per_step
        if self.ticks % sim.cfg.log_every:
            raise ValueError(f"SimConfig.log_every = {sim.cfg.log_every} must divide the "
                             f"policy's ticks_per_step = {self.ticks}")

    def init(self, s: SimState) -> PolicyCarry:
        """The carry of a run that starts at ``s`` (vmap-able)."""
        dtype = s.ctl.t_s.dtype
        a0 = jnp.zeros(3, dtype)
        log = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype),
                           jax.eval_shape(self.sim.step, s, jnp.zeros(2, dtype),
                                          Pushes.make(max_pushes=1, dtype=dtype),
                                          self.env.step_params(a0))[1])
        return PolicyCarry(sim=s, log=log, prev_action=a0, started=jnp.zeros((), bool))

    def act_on(self, obs):
        """[3] the policy's output for an observation [25 or 26] (a non-finite entry is read
        as 0, as the training environment zeroes it)."""
        obs = jnp.where(jnp.isfinite(obs), obs, 0.0)
        return jnp.clip(self.policy.act(obs), -1.0, 1.0)

    def applied_action(self, obs):
        """[3] the action applied for an observation [25 or 26]: the policy's output through
        ``PushRecoveryEnv.applied_action`` (with a residual policy, the rule's action plus the
        policy's; every closed loop, MJX or plain MuJoCo, acts through this)."""
        obs = jnp.where(jnp.isfinite(obs), obs, 0.0)  # as act_on reads it
        return self.env.applied_action(self.act_on(obs), obs)

    def action(self, c: PolicyCarry):
        """[3] the action applied in carry ``c`` (``applied_action``; 0 before the first
        step)."""
        a = self.applied_action(self.env.observe(c.sim, c.log, c.prev_action))
        return jnp.where(c.started, a, 0.0)

    def policy_step(self, c: PolicyCarry, v_ref_W, pushes: Pushes):
        """One action held for ``ticks_per_step`` ticks: (carry, TickLog [ticks/log_every])."""
        a = self.action(c)
        params = self.env.step_params(a)
        sim, logs = self.sim.rollout(c.sim, self.ticks, v_ref_W, pushes, params)
        return self.carry_after(sim, jax.tree.map(lambda x: x[-1], logs), a), logs

    @staticmethod
    def carry_after(sim: SimState, last_log: TickLog, action) -> PolicyCarry:
        """The carry after a policy step that took ``action`` [3] and ended in ``sim`` with the
        tick log ``last_log`` (what the next observation reads)."""
        return PolicyCarry(sim=sim, log=last_log, prev_action=action,
                           started=jnp.ones((), bool))

    def rollout(self, c: PolicyCarry, n_ticks: int, v_ref_W, pushes: Pushes,
                params: StepParams | None = None):
        """``n_ticks`` ticks (a multiple of ``ticks_per_step``; static) of the closed loop:
        (carry, TickLog [n_ticks / log_every]), like ``WalkingSim.rollout``. ``params`` must be
        None (the policy chooses them)."""
        if params is not None:
            raise ValueError("PolicyDriver.rollout: the policy chooses the step parameters; "
                             "params must be None")
        if n_ticks % self.ticks:
            raise ValueError(f"n_ticks must be a multiple of the policy's ticks_per_step = "
                             f"{self.ticks}, got {n_ticks}")

        def step(carry, _):
            return self.policy_step(carry, v_ref_W, pushes)

        c, logs = jax.lax.scan(step, c, None, length=n_ticks // self.ticks)
        return c, jax.tree.map(lambda x: jnp.reshape(x, (-1,) + x.shape[2:]), logs)
