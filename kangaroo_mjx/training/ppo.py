"""PPO for the push-recovery policy, built from Brax's public pieces, with full resume.

Why not ``brax.training.agents.ppo.train``: its checkpoints hold the parameters and the
normaliser only (no optimiser state, step counter or random keys; google/brax#655), a restore
restarts the optimiser and the step count, and its ``load_policy`` fails on ``train()``'s own
checkpoints. A run that must go on across machines and interruptions needs all of it. So the
loop is written here from Brax's pieces, unchanged: ``ppo_networks.make_ppo_networks`` (actor and
critic MLPs, 2 x 256 as in the paper), ``ppo_losses.compute_ppo_loss`` (clipped surrogate,
value loss, entropy, GAE with bootstrapping on truncation), ``gradients.loss_and_pgrad``,
``running_statistics`` (the observation normaliser), ``acting.generate_unroll`` and Brax's
``EpisodeWrapper``. One iteration (``PPOTrainer.iteration``, one jitted call) is Brax's
``training_step``: ``batch_size * num_minibatches / num_envs`` unrolls of ``unroll_length``
steps from every environment, the normaliser updated on them, then ``num_updates_per_batch``
passes of SGD over ``num_minibatches`` shuffled minibatches.

Differences from Brax's loop, on purpose:
  - environments are vmapped through ``cpu_batch.group_vmap`` (groups of lanes on the CPU, so
    large batches do not hit jaxlib 0.10's LAPACK hang);
  - the auto-reset draws a fresh episode (``env.reset`` with a key from the state) where an
    episode ended, instead of restoring each lane's first state: every episode starts from a new
    bank entry and first-push time;
  - ``TrainState`` holds everything a resume needs: parameters, normaliser, optimiser state,
    environment states, the random key, the iteration and step counters, and the push
    curriculum's levels (``curriculum_step``, an environment with ``push_curriculum``: the
    resolved pushes of an iteration's unrolls move them, and every environment draws from
    them in the next);
  - an environment whose observation is a dict (``privileged_critic``) gets Brax's obs keys:
    the actor reads ``"state"``, the critic ``"privileged_state"``.

Several devices (GPUs, or CPU devices under
``XLA_FLAGS=--xla_force_host_platform_device_count=N``, of one process or of several joined by
``distributed.initialize``): ``PPOTrainer(devices=...)`` (default: ``jax.devices()``, every
device of every process) shards the environment batch over a one-axis mesh ("envs") and replicates
the parameters, normaliser and optimiser state; ``jax.jit`` partitions the iteration (GSPMD) and
inserts the collectives (the gradient means, the minibatch shuffle). The math is that of one
device with the same seed and total batch; only the order of floating-point sums differs.
``num_envs`` must be a multiple of the number of devices.

Checkpoints (``checkpoint.py``) write the ``TrainState`` atomically with the wall time and a
fingerprint of the configuration; a checkpoint is a plain array per leaf, whatever the devices.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.envs.wrappers.training import EpisodeWrapper
from brax.training import acting, gradients, types
from brax.training import networks as brax_networks
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from flax import struct

from kangaroo_mjx.cpu_batch import group_vmap
from kangaroo_mjx.envs.push_recovery import (
    CELL_NAMES,
    N_CELLS,
    RESOLVED_INFO,
    update_push_levels,
)
from kangaroo_mjx.training import jax_compat
from kangaroo_mjx.validation import check_int, check_range

jax_compat.install()  # Brax 0.14 calls jax.device_put_replicated, which jax >= 0.10 lacks


def initial_policy_params(params, action_std: float, mean_scale: float):
    """Brax's freshly initialised tanh-normal actor, reshaped so that it starts near the
    nominal action with a chosen exploration noise (the recommendation of Andrychowicz et al.,
    "What matters in on-policy RL", 2021: a last layer 100 times smaller, a lower initial std).

    The actor's last layer outputs ``[loc (A), raw_scale (A)]`` and Brax's distribution takes
    ``std = softplus(raw_scale) + 0.001``. Here the mean half of its kernel is multiplied by
    ``mean_scale`` and its bias zeroed; the scale half of the kernel is multiplied by
    ``mean_scale`` too and its bias set to ``softplus^-1(action_std - 0.001)``, so every state
    starts at about ``action_std``. The network's structure is Brax's, unchanged.

    Args:
      params: the actor's parameters from ``policy_network.init`` (``{"params": {"hidden_0":
        ..., "hidden_K": {"kernel": [H, 2A], "bias": [2A]}}}``).
      action_std: pre-tanh std of the initial policy, in (0.001, 2].
      mean_scale: factor on the last layer's weights, in [0, 1].

    Returns:
      The parameters, same structure.
    """
    layers = params["params"]
    last = max((k for k in layers if k.startswith("hidden_")), key=lambda k: int(k[7:]))
    kernel, bias = layers[last]["kernel"], layers[last]["bias"]
    n = bias.shape[-1] // 2
    raw = math.log(math.expm1(action_std - 0.001))  # softplus^-1
    new_last = dict(layers[last], kernel=kernel * mean_scale,
                    bias=jnp.concatenate([jnp.zeros_like(bias[:n]),
                                          jnp.full_like(bias[n:], raw)]))
    return {**params, "params": {**layers, last: new_last}}


def observation_normalizer(normalize: bool, clip_std: float):
    """The networks' observation preprocessing: Brax's running-statistics normalisation,
    clipped to ``+-clip_std`` (0: unclipped), or none (``normalize`` False)."""
    if not normalize:
        return lambda x, _: x
    return functools.partial(running_statistics.normalize, max_abs_value=clip_std or None)


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters (Brax's names; see ``brax.training.agents.ppo.train``).

    ``init_action_std`` and ``init_mean_scale`` shape the initial policy (``initial_policy_params``)
    and are not Brax's: Brax's tanh-normal actor starts at a pre-tanh std of softplus(0) = 0.69,
    i.e. a region angle theta with a spread of about 50 deg redrawn at every 20 ms step, which
    makes the robot fall or trip over its own legs whatever the mean does.

    Environment steps per iteration: ``batch_size * num_minibatches * unroll_length``;
    ``batch_size * num_minibatches`` must be a multiple of ``num_envs``.
    """

    num_envs: int = 64
    unroll_length: int = 20
    batch_size: int = 64
    num_minibatches: int = 4
    num_updates_per_batch: int = 4
    learning_rate: float = 3e-4
    entropy_cost: float = 1e-3
    discounting: float = 0.99
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    reward_scaling: float = 0.1
    max_grad_norm: float = 1.0
    normalize_observations: bool = True
    # normalised observations clipped to +-obs_clip_std (Brax's max_abs_value); 0 = unclipped
    obs_clip_std: float = 5.0
    policy_hidden_layer_sizes: tuple = (256, 256)
    value_hidden_layer_sizes: tuple = (256, 256)
    # the initial policy (see PPOTrainer.init): its pre-tanh action std, and the factor on the
    # last layer's mean weights (0.01: the initial mean action is close to 0, i.e. nominal)
    init_action_std: float = 0.15
    init_mean_scale: float = 0.01
    # a policy folder (``policy.save_policy``, e.g. from ``training.imitation``) whose actor and
    # observation normaliser start the run instead (``train.start_from_policy``); "" = none
    init_policy: str = ""
    # the first iterations update the critic alone (the actor's parameters stay; its Adam
    # moments do follow its gradients): a critic that starts cold under a good actor, e.g.
    # one from init_policy, first learns that actor's values
    critic_warmup_iterations: int = 0
    seed: int = 0

    def __post_init__(self):
        for n, hi in (("num_envs", 1 << 20), ("unroll_length", 10000), ("batch_size", 1 << 20),
                      ("num_minibatches", 4096), ("num_updates_per_batch", 1000)):
            check_int(n, getattr(self, n), 1, hi)
        if (self.batch_size * self.num_minibatches) % self.num_envs:
            raise ValueError(f"batch_size * num_minibatches = "
                             f"{self.batch_size * self.num_minibatches} must be a multiple of "
                             f"num_envs = {self.num_envs}")
        check_range("learning_rate", self.learning_rate, 0.0, 1.0, lo_open=True)
        check_range("entropy_cost", self.entropy_cost, 0.0, 1.0)
        check_range("discounting", self.discounting, 0.0, 1.0, lo_open=True)
        check_range("gae_lambda", self.gae_lambda, 0.0, 1.0)
        check_range("clipping_epsilon", self.clipping_epsilon, 0.0, 1.0, lo_open=True)
        check_range("reward_scaling", self.reward_scaling, 0.0, 1e3, lo_open=True)
        check_range("max_grad_norm", self.max_grad_norm, 0.0, 1e6, lo_open=True)
        check_range("obs_clip_std", self.obs_clip_std, 0.0, 1e6)
        check_range("init_action_std", self.init_action_std, 0.01, 2.0)
        check_range("init_mean_scale", self.init_mean_scale, 0.0, 1.0)
        check_int("critic_warmup_iterations", self.critic_warmup_iterations, 0, 10**6)
        if not isinstance(self.init_policy, str):
            raise ValueError(f"init_policy must be a policy folder's path (a string) or '', "
                             f"got {self.init_policy!r}")

    @property
    def steps_per_iteration(self) -> int:
        """Environment (policy) steps collected per iteration."""
        return self.batch_size * self.num_minibatches * self.unroll_length


@struct.dataclass
class TrainState:
    """Everything a resumed run needs (a pytree; counters are int32/int64 arrays).

    Attributes:
      params: ``ppo_losses.PPONetworkParams`` (policy and value parameters).
      normalizer: running statistics of the observations.
      opt_state: optax state of the optimiser.
      env_state: the batched environment state (``brax.envs.base.State``, leaves [num_envs,
        ...]).
      key: PRNG key of the next iteration.
      iteration: [] iterations done.
      env_steps: [] environment steps collected.
      push_level_N: [C] the push curriculum's force levels per cell [N]
        (``envs.push_recovery``, ``push_curriculum``), None without one. They live here, not
        only in the environments' states, so that a compact checkpoint keeps them.
    """

    params: ppo_losses.PPONetworkParams
    normalizer: running_statistics.RunningStatisticsState
    opt_state: optax.OptState
    env_state: object
    key: jax.Array
    iteration: jax.Array
    env_steps: jax.Array
    push_level_N: jax.Array | None = None


class _TrainingEnv:
    """The environment as the loop runs it: episode counters and truncation (Brax's
    ``EpisodeWrapper``), a grouped vmap, and an auto-reset that starts a fresh episode."""

    def __init__(self, env, episode_length: int, nv: int):
        self.env = env
        self._episode = EpisodeWrapper(env, episode_length, 1)
        self._reset = group_vmap(self._episode.reset, nv)
        self._step = group_vmap(self._step_one, nv)

    @property
    def observation_size(self):
        return self.env.observation_size

    @property
    def action_size(self):
        return self.env.action_size

    def reset(self, keys):
        st = self._reset(keys)
        st.info["reset_key"] = keys
        return st

    def _step_one(self, state, action):
        key, k_new = jax.random.split(state.info["reset_key"])
        nstate = self._episode.step(state, action)
        fresh = self._episode.reset(k_new)
        done = nstate.done > 0

        def pick(a, b):
            return jnp.where(done, a, b)

        # where an episode ended, the next step starts from a fresh one; the reward, done and
        # truncation of the step that ended it are kept for the learner
        info = dict(nstate.info)
        info["reset_key"] = key
        info["steps"] = jnp.where(done, 0.0, nstate.info["steps"])
        return nstate.replace(pipeline_state=jax.tree.map(pick, fresh.pipeline_state,
                                                          nstate.pipeline_state),
                              obs=jax.tree.map(pick, fresh.obs, nstate.obs), info=info)

    def step(self, state, action):
        return self._step(state, action)


class PPOTrainer:
    """Brax PPO on a push-recovery environment; ``iteration`` is pure and jitted.

    Args:
      env: ``envs.push_recovery.PushRecoveryEnv`` (unwrapped), or any Brax env.
      cfg: PPOConfig.
      episode_length: policy steps per episode (truncation).
      nv: size of the matrices MJX factorises, for the CPU's lane groups (``cpu_batch``);
        None = ``env.sim.m.nv``.
      devices: the devices to shard the environments over; None = ``jax.devices()`` (every
        device of every process).

    Raises:
      ValueError: if ``num_envs`` is not a multiple of the number of devices.
    """

    def __init__(self, env, cfg: PPOConfig, episode_length: int, nv: int | None = None,
                 devices=None):
        self.cfg = cfg
        self.devices = list(jax.devices() if devices is None else devices)
        if cfg.num_envs % len(self.devices):
            raise ValueError(f"num_envs = {cfg.num_envs} must be a multiple of the number of "
                             f"devices, {len(self.devices)}")
        mesh = jax.sharding.Mesh(np.asarray(self.devices), ("envs",))
        self._shard = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("envs"))
        self._replicate = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
        self.env = _TrainingEnv(env, episode_length, env.sim.m.nv if nv is None else nv)
        normalize = observation_normalizer(cfg.normalize_observations, cfg.obs_clip_std)
        # a dict observation (``privileged_critic``): the actor reads "state", the critic
        # "privileged_state" (Brax's obs keys)
        self.privileged = isinstance(env.observation_size, dict)
        keys = (dict(policy_obs_key="state", value_obs_key="privileged_state")
                if self.privileged else {})
        self.networks = ppo_networks.make_ppo_networks(
            env.observation_size, env.action_size, preprocess_observations_fn=normalize,
            policy_hidden_layer_sizes=tuple(cfg.policy_hidden_layer_sizes),
            value_hidden_layer_sizes=tuple(cfg.value_hidden_layer_sizes), **keys)
        self.make_policy = ppo_networks.make_inference_fn(self.networks)
        self.optimizer = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm),
                                     optax.adam(cfg.learning_rate))
        loss_fn = functools.partial(
            ppo_losses.compute_ppo_loss, ppo_network=self.networks,
            entropy_cost=cfg.entropy_cost, discounting=cfg.discounting,
            reward_scaling=cfg.reward_scaling, gae_lambda=cfg.gae_lambda,
            clipping_epsilon=cfg.clipping_epsilon, normalize_advantage=True)
        self._loss_and_grad = gradients.loss_and_pgrad(loss_fn, pmap_axis_name=None,
                                                       has_aux=True)
        env_cfg = getattr(env, "cfg", None)
        self.curriculum = env_cfg if getattr(env_cfg, "push_curriculum", False) else None
        self._settle_steps = int(getattr(env, "curriculum_settle_steps", 0))
        self._extra_fields = ("truncation", "episode_metrics", "episode_done") + (
            RESOLVED_INFO if self.curriculum is not None else ())
        self.iteration = jax.jit(self._iteration)

    def place(self, ts: TrainState) -> TrainState:
        """``ts`` on the trainer's devices: the environment states sharded along their batch
        axis, everything else replicated (one device: all on it)."""
        rest = ts.replace(env_state=None)
        return jax.device_put(rest, self._replicate).replace(
            env_state=jax.device_put(ts.env_state, self._shard))

    # ------------------------------------------------------------------ state
    def init(self, key=None) -> TrainState:
        """A fresh run: initial parameters, normaliser, optimiser, environments."""
        key = jax.random.PRNGKey(self.cfg.seed) if key is None else key
        k_pol, k_val, k_env, k_next = jax.random.split(key, 4)
        normalizer = running_statistics.init_state(observation_spec(self.env.observation_size))
        params = ppo_losses.PPONetworkParams(
            policy=initial_policy_params(self.networks.policy_network.init(k_pol),
                                         self.cfg.init_action_std, self.cfg.init_mean_scale),
            value=self.networks.value_network.init(k_val))
        env_state = self.reset_envs(k_env)
        levels = None
        if self.curriculum is not None:
            levels = jnp.full((N_CELLS,), self.curriculum.curriculum_force_init_N, jnp.float32)
        return self.place(TrainState(params=params, normalizer=normalizer,
                                     opt_state=self.optimizer.init(params), env_state=env_state,
                                     key=k_next, iteration=jnp.zeros((), jnp.int32),
                                     env_steps=jnp.zeros((), jnp.int32), push_level_N=levels))

    def reset_envs(self, key):
        """A fresh episode in each of the ``num_envs`` environments (batched state)."""
        keys = jax.device_put(jax.random.split(key, self.cfg.num_envs), self._shard)
        return jax.jit(self.env.reset, out_shardings=self._shard)(keys)

    def policy(self, ts: TrainState, deterministic: bool = True):
        """The policy ``obs -> (action, extras)`` of a train state (``obs`` as the environment
        gives it: with a privileged critic, the dict)."""
        return self.make_policy((ts.normalizer, ts.params.policy), deterministic=deterministic)

    # ------------------------------------------------------------------ one iteration
    def _minibatch(self, carry, data, normalizer, actor_on):
        opt_state, params, key = carry
        key, k_loss = jax.random.split(key)
        (_, metrics), grads = self._loss_and_grad(params, normalizer, data, k_loss)
        updates, opt_state = self.optimizer.update(grads, opt_state)
        # critic warm-up: the actor's step is zero
        updates = updates.replace(policy=jax.tree.map(
            lambda u: jnp.where(actor_on, u, jnp.zeros_like(u)), updates.policy))
        return (opt_state, optax.apply_updates(params, updates), key), metrics

    def _sgd_pass(self, carry, _, data, normalizer, actor_on):
        opt_state, params, key = carry
        key, k_perm, k_grad = jax.random.split(key, 3)
        n_mb = self.cfg.num_minibatches

        def shuffle(x):
            x = jax.random.permutation(k_perm, x)
            return jnp.reshape(x, (n_mb, -1) + x.shape[1:])

        (opt_state, params, _), metrics = jax.lax.scan(
            functools.partial(self._minibatch, normalizer=normalizer, actor_on=actor_on),
            (opt_state, params, k_grad), jax.tree.map(shuffle, data), length=n_mb)
        return (opt_state, params, key), metrics

    def _collect(self, ts: TrainState, key):
        """The iteration's unrolls of every environment from ``ts`` (the curriculum's levels
        handed to the environments first): (env_state, data), data's leaves
        ``[n_unrolls * num_envs, unroll_length, ...]``."""
        cfg = self.cfg
        policy = self.make_policy((ts.normalizer, ts.params.policy))

        def unroll(carry, _):
            state, key = carry
            key, k = jax.random.split(key)
            state, data = acting.generate_unroll(
                self.env, state, policy, k, cfg.unroll_length,
                extra_fields=self._extra_fields)
            return (state, key), data

        n_unrolls = cfg.batch_size * cfg.num_minibatches // cfg.num_envs
        env_state = ts.env_state
        if self.curriculum is not None:  # the levels of the train state into every env
            env_state = _with_levels(env_state, ts.push_level_N)
        (env_state, _), data = jax.lax.scan(unroll, (env_state, key), None, length=n_unrolls)
        # [n_unrolls, T, num_envs, ...] -> [n_unrolls * num_envs, T, ...]
        data = jax.tree.map(lambda x: jnp.swapaxes(x, 1, 2), data)
        data = jax.tree.map(lambda x: jnp.reshape(x, (-1,) + x.shape[2:]), data)
        return env_state, data

    def _update(self, ts: TrainState, data, key):
        """The iteration's update on its data (``_collect``): the observation normaliser, then
        ``num_updates_per_batch`` SGD passes (the actor held during the critic's warm-up):
        (normalizer, opt_state, params, actor_on, losses)."""
        cfg = self.cfg
        normalizer = running_statistics.update(ts.normalizer, data.observation)
        actor_on = ts.iteration >= cfg.critic_warmup_iterations
        (opt_state, params, _), losses = jax.lax.scan(
            functools.partial(self._sgd_pass, data=data, normalizer=normalizer,
                              actor_on=actor_on),
            (ts.opt_state, ts.params, key), None, length=cfg.num_updates_per_batch)
        return normalizer, opt_state, params, actor_on, losses

    def _iteration(self, ts: TrainState):
        """One PPO iteration: (new TrainState, metrics of its unrolls and losses)."""
        cfg = self.cfg
        k_sgd, k_unroll, k_next = jax.random.split(ts.key, 3)
        env_state, data = self._collect(ts, k_unroll)
        normalizer, opt_state, params, actor_on, losses = self._update(ts, data, k_sgd)
        metrics = {k: jnp.mean(v) for k, v in losses.items()}
        metrics["actor_updated"] = actor_on.astype(jnp.float32)
        metrics.update(_unroll_metrics(data))
        metrics.update(self._diagnostics(ts.params, params, normalizer, data))
        levels = ts.push_level_N
        if self.curriculum is not None:
            # while every episode is younger than the settling time (after a fresh start or
            # a compact resume), the falls resolve before the survivals: the levels wait
            settled = jnp.max(ts.env_state.info["steps"]) >= self._settle_steps
            levels, m_cur = curriculum_step(self.curriculum, levels,
                                            data.extras["state_extras"], settled)
            metrics.update(m_cur)  # (the next iteration hands the levels to the envs)
        new = TrainState(params=params, normalizer=normalizer, opt_state=opt_state,
                         env_state=env_state, key=k_next, iteration=ts.iteration + 1,
                         env_steps=ts.env_steps + cfg.steps_per_iteration,
                         push_level_N=levels)
        return new, metrics

    def _diagnostics(self, old: ppo_losses.PPONetworkParams, new: ppo_losses.PPONetworkParams,
                     normalizer, data: types.Transition) -> dict:
        """PPO's health on this iteration's data [B, T, ...]: the explained variance of the
        critic before the update, ``1 - Var(v_target - V) / Var(v_target)`` with the GAE value
        targets of Brax's loss (1: the critic predicts the returns, 0: no better than their
        mean), and the clip fraction of the updated policy, the share of transitions whose
        probability ratio to the behaviour policy lies outside ``1 +- clipping_epsilon``."""
        cfg = self.cfg
        d = jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), data)  # time-major [T, B, ...]
        value = functools.partial(self.networks.value_network.apply, normalizer, old.value)
        baseline = value(d.observation)
        bootstrap = value(jax.tree.map(lambda x: x[-1], d.next_observation))
        truncation = d.extras["state_extras"]["truncation"]
        vs, _ = ppo_losses.compute_gae(
            truncation=truncation, termination=(1 - d.discount) * (1 - truncation),
            rewards=d.reward * cfg.reward_scaling, values=baseline, bootstrap_value=bootstrap,
            lambda_=cfg.gae_lambda, discount=cfg.discounting)
        explained = 1.0 - jnp.var(vs - baseline) / jnp.maximum(jnp.var(vs), 1e-12)
        logits = self.networks.policy_network.apply(normalizer, new.policy, d.observation)
        log_p = self.networks.parametric_action_distribution.log_prob(
            logits, d.extras["policy_extras"]["raw_action"])
        ratio = jnp.exp(log_p - d.extras["policy_extras"]["log_prob"])
        clipped = jnp.abs(ratio - 1.0) > cfg.clipping_epsilon
        return {"explained_variance": explained,
                "clip_fraction": jnp.mean(clipped.astype(jnp.float32))}


def _unroll_metrics(data: types.Transition) -> dict:
    """Per-step means of the unrolls' rewards and terms, and the rates of episode ends."""
    se = data.extras["state_extras"]
    done = se["episode_done"]
    ended = jnp.maximum(jnp.sum(done), 1.0)
    em = se["episode_metrics"]
    out = {"step_reward": jnp.mean(data.reward),
           "episodes_ended": jnp.sum(done),
           "episode_return": jnp.sum(em["sum_reward"] * done) / ended,
           "episode_length": jnp.sum(em["length"] * done) / ended,
           "truncation_rate": jnp.sum(se["truncation"]) / ended}
    for k, v in em.items():
        if k.startswith("reward/"):
            out[k] = jnp.sum(v * done) / jnp.maximum(jnp.sum(em["length"] * done), 1.0)
    # the fall flag ends an episode, so an episode sums it to 0 or 1; self_collision is the
    # same where a touch ends the episode, else 1 per touch (the rate: episodes with one);
    # the pushes metric is 1 on each step where a push starts
    for k in ("fell", "self_collision"):
        if k in em:
            out[f"{k}_rate"] = jnp.sum(jnp.minimum(em[k], 1.0) * done) / ended
    if "self_collision" in em:
        out["touches_per_episode"] = jnp.sum(em["self_collision"] * done) / ended
    if "pushes" in em:
        out["pushes_per_episode"] = jnp.sum(em["pushes"] * done) / ended
    return out


def observation_spec(observation_size):
    """Brax's spec of the observations: one array, or a dict of them (privileged critic)."""
    if isinstance(observation_size, dict):
        return {k: specs.Array((n,), jnp.float32) for k, n in observation_size.items()}
    return specs.Array((observation_size,), jnp.float32)


def actor_normalizer(normalizer):
    """The actor's part of the observation normaliser (a policy folder's): the normaliser
    itself, or its ``"state"`` entry where the observation is a dict (privileged critic;
    Brax's ``normalizer_select``, as its policy network reads it)."""
    if isinstance(normalizer.mean, dict):
        return brax_networks.normalizer_select(normalizer, "state")
    return normalizer


def _with_levels(env_state, levels_N):
    """The batched environment state with every environment's curriculum levels set."""
    info = dict(env_state.info)
    info["push_level_N"] = jnp.broadcast_to(levels_N.astype(info["push_level_N"].dtype),
                                            info["push_level_N"].shape)
    return env_state.replace(info=info)


def curriculum_step(env_cfg, levels_N, state_extras: dict, settled=True):
    """The push curriculum's update from one iteration's unrolls (``update_push_levels``):
    (new levels [C] [N], metrics); the levels stay where ``settled`` [] is False. The metrics:
    the survival rate of the resolved pushes from the paper's range (``push_success_paper``)
    and of the curriculum's (``push_success_curriculum``), their counts, the mean level,
    whether the levels moved (``curriculum_settled``), and per cell (``cell/<name>/`` +
    ``level_N``, ``pushes``, ``success``; ``CELL_NAMES``) the new level, the curriculum pushes
    it resolved and their survival rate (NaN where none)."""
    cells = state_extras["push_resolved_cell"]
    ok = state_extras["push_resolved_ok"]
    paper = state_extras["push_resolved_paper"]
    new, n, rate = update_push_levels(env_cfg, levels_N, cells, ok, paper)
    new = jnp.where(settled, new, levels_N)
    resolved = (cells >= 0).astype(jnp.float32)
    is_paper = resolved * (paper > 0.5)
    n_paper, n_cur = jnp.sum(is_paper), jnp.sum(resolved - is_paper)
    out = {"pushes_resolved_paper": n_paper, "pushes_resolved_curriculum": n_cur,
           "push_success_paper": jnp.sum(is_paper * ok) / jnp.maximum(n_paper, 1.0),
           "push_success_curriculum": jnp.sum((resolved - is_paper) * ok)
           / jnp.maximum(n_cur, 1.0),
           "push_level_mean_N": jnp.mean(new),
           "curriculum_settled": jnp.asarray(settled, jnp.float32)}
    for i, name in enumerate(CELL_NAMES):
        out[f"cell/{name}/level_N"] = new[i]
        out[f"cell/{name}/pushes"] = n[i]
        out[f"cell/{name}/success"] = jnp.where(n[i] > 0, rate[i], jnp.nan)
    return new, out
