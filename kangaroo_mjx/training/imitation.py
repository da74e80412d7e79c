"""Behaviour cloning of a teacher into Brax's PPO actor: a policy folder that PPO starts from.

Usage::

    python -m kangaroo_mjx.training.imitation --out DIR [--envs 64] [--steps 400]
        [--rounds 2] [--noise 0.3] [--epochs 60] [--seed 0] [--preset cpu] [--setup learn]
        [--set SECTION.KEY=VALUE ...]

PPO from a near-nominal actor (``ppo.initial_policy_params``) learns little in the policy
steps a CPU run reaches (``docs/benchmarks.md``, the PPO sections). The teacher here is
``region_rule.CaptureRegionRule``, which turns the footstep region toward the capture point
from the policy's own observation. Its action is cloned into the actor of the paper's
networks (Brax's ``make_ppo_networks``, 2 x 256), and the result is a policy folder
(``policy.save_policy``) that every tool loads, and that ``make train`` starts PPO from with
``--set ppo.init_policy=DIR``.

The teacher's settings are the ``rule`` section of the configuration (``--set
rule.path_clear_x_m=0.25``), the environment and controller those of the training run
(``train.resolve_config``: ``--preset``, ``--setup`` and the other sections of ``--set``).
The default ``--setup`` is ``learn``: the default setup's controller and task with the
paper's direct action (a clone needs an action of its own; the default setup's action is a
correction of the rule's).

The states come from the training environment (``envs.push_recovery.PushRecoveryEnv``, the
training pushes, episodes restarted where they end), in ``rounds`` rounds of DAgger (Ross et
al., 2011): round 1 drives the robots with the teacher's action plus Gaussian noise of std
``noise`` on each action component (so that states off the teacher's path are seen), later
rounds with the current student's action plus the same noise. Every visited state is labelled
with the teacher's action, and after each round the actor is fitted to all labels gathered so
far:

    loss = mean ||tanh(loc(x)) - a_teacher||^2 + mean (std(x) - std_0)^2

where ``x`` is the observation normalised by Brax's running statistics of all gathered states
(the normaliser that goes into the folder), ``loc`` and ``std`` Brax's tanh-normal head, and
``std_0`` = ``ppo.init_action_std`` (PPO's exploration noise at its start). Adam, minibatches
of 256, ``epochs`` passes per round. The value network is not fitted (PPO starts it fresh).
Progress: one line per 50 gathered steps, per round and per 10 epochs; ``DIR/imitation.json``
holds the losses and the agreement with the teacher (mean |d theta| [deg]) per round. The
folder is written once, atomically, at the end (a run is about half an hour of the 2-core CPU
with the defaults; an interrupted run leaves no folder and is started again).
"""

from __future__ import annotations

import argparse
import datetime
import logging
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from kangaroo_mjx.envs.push_recovery import actor_observation
from kangaroo_mjx.policy import save_policy
from kangaroo_mjx.region_rule import CaptureRegionRule
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.training.ppo import initial_policy_params
from kangaroo_mjx.training.train import _commit, build, resolve_config, setup_of

# Brax's modules are imported in the functions that use them (policy.py says why)
log = logging.getLogger("kangaroo_mjx.training.imitation")


def gather(env, drive, teacher, key, n_envs: int, n_steps: int, noise: float):
    """States of ``n_envs`` environments over ``n_steps`` policy steps, with teacher labels.

    Args:
      env: ``ppo._TrainingEnv`` of a ``PushRecoveryEnv`` (episodes restart where they end).
      drive: ``obs [B, 25] -> action [B, 3]`` that moves the robots (before noise).
      teacher: ``obs [B, 25] -> action [B, 3]``, the labels.
      key: PRNG key.
      n_envs, n_steps: batch and length.
      noise: std of the Gaussian added to each component of ``drive``'s action.

    Returns:
      (obs [n_envs * n_steps, 25], labels [n_envs * n_steps, 3], numpy float32; the number of
      episodes that ended).
    """
    k_reset, k_run = jax.random.split(key)
    st = jax.jit(env.reset)(jax.random.split(k_reset, n_envs))

    def one(carry, k):
        st, ended = carry
        obs = actor_observation(st.obs)
        a = jnp.clip(drive(obs) + noise * jax.random.normal(k, (n_envs, 3), obs.dtype),
                     -1.0, 1.0)
        nst = env.step(st, a)
        return (nst, ended + jnp.sum(nst.done > 0)), (obs, teacher(obs))

    chunk = 50
    run = jax.jit(lambda c, ks: jax.lax.scan(one, c, ks))
    carry, out_o, out_l = (st, jnp.zeros((), jnp.int32)), [], []
    t0 = time.perf_counter()
    for i in range(0, n_steps, chunk):
        k_run, k = jax.random.split(k_run)
        carry, (o, lab) = run(carry, jax.random.split(k, min(chunk, n_steps - i)))
        out_o.append(np.asarray(o, np.float32).reshape(-1, o.shape[-1]))
        out_l.append(np.asarray(lab, np.float32).reshape(-1, 3))
        log.info("[imitation gather] step %d/%d  episodes ended %d  wall %.0f s",
                 min(i + chunk, n_steps), n_steps, int(carry[1]), time.perf_counter() - t0)
    obs, lab = np.concatenate(out_o), np.concatenate(out_l)
    keep = np.all(np.isfinite(obs), axis=1) & np.all(np.isfinite(lab), axis=1)
    return obs[keep], lab[keep], int(carry[1])


def fit_actor(networks, params, obs, labels, *, std0: float, epochs: int, key,
              lr: float = 1e-3, batch: int = 256):
    """Fit the actor's deterministic action ``tanh(loc)`` to ``labels`` (module docstring).

    Args:
      networks: Brax ``PPONetworks``.
      params: the actor's parameters to start from.
      obs: [N, 25] observations; labels: [N, 3] teacher actions in [-1, 1].
      std0: the pre-tanh std the fitted actor keeps.
      epochs: passes over the data.
      key: PRNG key (minibatch order).
      lr: Adam's learning rate; batch: minibatch size.

    Returns:
      (normalizer, params, losses: list of the mean loss per epoch).
    """
    from brax.training.acme import running_statistics, specs

    normalizer = running_statistics.init_state(specs.Array((obs.shape[1],), jnp.float32))
    normalizer = running_statistics.update(normalizer, jnp.asarray(obs))
    opt = optax.adam(lr)
    opt_state = opt.init(params)
    x_all, y_all = jnp.asarray(obs), jnp.asarray(labels)
    n_act = labels.shape[1]

    def loss_fn(p, x, y):
        out = networks.policy_network.apply(normalizer, p, x)
        loc, raw = out[..., :n_act], out[..., n_act:]
        std = jax.nn.softplus(raw) + 0.001  # Brax's NormalTanhDistribution
        return jnp.mean(jnp.sum((jnp.tanh(loc) - y) ** 2, -1)) + jnp.mean((std - std0) ** 2)

    @jax.jit
    def epoch(p, o, k):
        n = x_all.shape[0] // batch
        perm = jax.random.permutation(k, x_all.shape[0])[:n * batch].reshape(n, batch)

        def mb(c, idx):
            p, o = c
            val, g = jax.value_and_grad(loss_fn)(p, x_all[idx], y_all[idx])
            upd, o = opt.update(g, o, p)
            return (optax.apply_updates(p, upd), o), val

        (p, o), vals = jax.lax.scan(mb, (p, o), perm)
        return p, o, jnp.mean(vals)

    losses = []
    for e in range(epochs):
        key, k = jax.random.split(key)
        params, opt_state, val = epoch(params, opt_state, k)
        losses.append(float(val))
        if (e + 1) % 10 == 0 or e == epochs - 1:
            log.info("[imitation fit] epoch %d/%d  loss %.5f", e + 1, epochs, losses[-1])
    return normalizer, params, losses


def run(cfg: dict, out_dir, *, n_envs: int, n_steps: int, rounds: int, noise: float,
        epochs: int, seed: int, commit: str | None = None) -> dict:
    """Clone the capture-region rule into a policy folder ``out_dir`` (module docstring).

    Args:
      cfg: the resolved training configuration (``train.resolve_config``); its sections set
        the teacher (``rule``), the environment and controller, and the networks (``ppo``).
      out_dir: the policy folder to write.
      n_envs, n_steps: environments and policy steps gathered per round.
      rounds: DAgger rounds (>= 1).
      noise: std of the exploration noise on each action component.
      epochs: fitting passes per round.
      seed: PRNG seed (gathering and fitting).
      commit: the source commit, for metrics.json.

    Returns:
      The metrics written to ``out_dir/metrics.json``.
    """
    from brax.training.agents.ppo import networks as ppo_networks

    t_start = time.perf_counter()
    rule = CaptureRegionRule(setup_of(cfg))  # (refuses a residual action: nothing to clone)
    # the training run's environment and networks (state bank, controller mode and settings)
    env, trainer = build(cfg)
    env_cfg, ppo_cfg = env.cfg, trainer.cfg
    networks = trainer.networks
    key = jax.random.PRNGKey(seed)
    key, k_init = jax.random.split(key)
    params = initial_policy_params(networks.policy_network.init(k_init),
                                   ppo_cfg.init_action_std, ppo_cfg.init_mean_scale)
    teacher = rule.act
    all_o, all_l, report = [], [], []
    normalizer = None
    for r in range(rounds):
        key, k_g, k_f = jax.random.split(key, 3)
        if r == 0:
            drive = teacher
        else:
            infer = ppo_networks.make_inference_fn(networks)((normalizer, params),
                                                             deterministic=True)
            drive = lambda o, infer=infer: infer(o, jax.random.PRNGKey(0))[0]  # noqa: E731
        o, lab, ended = gather(trainer.env, drive, teacher, k_g, n_envs, n_steps, noise)
        all_o.append(o)
        all_l.append(lab)
        obs, labels = np.concatenate(all_o), np.concatenate(all_l)
        log.info("[imitation] round %d/%d: %d states (%d episodes ended), %d in all", r + 1,
                 rounds, len(o), ended, len(obs))
        normalizer, params, losses = fit_actor(networks, params, obs, labels,
                                               std0=ppo_cfg.init_action_std, epochs=epochs,
                                               key=k_f)
        infer = ppo_networks.make_inference_fn(networks)((normalizer, params),
                                                         deterministic=True)
        a = np.asarray(jax.jit(lambda x, f=infer: f(x, jax.random.PRNGKey(0))[0])(obs))
        dth = np.degrees(np.abs(a[:, 2] - labels[:, 2]) * env_cfg.theta_max_rad)
        report.append(dict(round=r + 1, states=int(len(o)), episodes_ended=ended,
                           loss_first=losses[0], loss_last=losses[-1],
                           mean_abs_dtheta_deg=float(dth.mean()),
                           p95_abs_dtheta_deg=float(np.percentile(dth, 95)),
                           teacher_turns=float(np.mean(np.abs(labels[:, 2]) > 1e-6))))
        log.info("[imitation] round %d: loss %.5f -> %.5f, |d theta| mean %.2f deg, "
                 "95th percentile %.2f deg", r + 1, losses[0], losses[-1],
                 report[-1]["mean_abs_dtheta_deg"], report[-1]["p95_abs_dtheta_deg"])
    out_dir = pathlib.Path(out_dir)
    config = dict(cfg, imitation=dict(n_envs=n_envs, n_steps=n_steps, rounds=rounds,
                                      noise=noise, epochs=epochs, seed=seed,
                                      teacher=rule.name))
    metrics = dict(kind="imitation", teacher=rule.name, states=int(sum(map(len, all_o))),
                   rounds=report, wall_s=time.perf_counter() - t_start,
                   device=jax.devices()[0].platform, commit=commit,
                   date=datetime.datetime.now(datetime.UTC).isoformat(),
                   env_steps=0)
    save_policy(out_dir, normalizer, params, config, metrics)
    write_json_atomic(out_dir / "imitation.json", dict(report=report))
    log.info("[imitation] wrote %s in %.0f s", out_dir, metrics["wall_s"])
    return metrics


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kangaroo_mjx.training.imitation",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=pathlib.Path, required=True, help="the policy folder")
    ap.add_argument("--preset", default="cpu", choices=("cpu", "gpu"))
    ap.add_argument("--setup", default="learn",
                    help="a preset of config.PRESETS whose action is the direct (f, r, theta): "
                         "learn (default), capacity or paper")
    ap.add_argument("--envs", type=int, default=64)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--noise", type=float, default=0.3)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    a = ap.parse_args(argv)
    for name, v, lo, hi in (("--envs", a.envs, 1, 65536), ("--steps", a.steps, 1, 100000),
                            ("--rounds", a.rounds, 1, 20), ("--epochs", a.epochs, 1, 10000)):
        if not lo <= v <= hi:
            ap.error(f"{name} must be in [{lo}, {hi}], got {v}")
    if not 0.0 <= a.noise <= 2.0:
        ap.error(f"--noise must be in [0, 2], got {a.noise:g}")
    if (a.out / "policy.msgpack").exists():
        ap.error(f"--out {a.out} already holds a policy; choose another folder")
    try:
        cfg = resolve_config(a.preset, a.set, a.setup)
    except ValueError as e:
        ap.error(str(e))
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    run(cfg, a.out, n_envs=a.envs, n_steps=a.steps, rounds=a.rounds, noise=a.noise,
        epochs=a.epochs, seed=a.seed, commit=_commit())
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
