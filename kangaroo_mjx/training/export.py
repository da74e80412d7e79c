"""Command line: export the policy of a training run to a policy folder (``kangaroo_mjx.policy``).

Usage::

    python -m kangaroo_mjx.training.export RUN_DIR [--out DIR]

Reads ``RUN_DIR/checkpoint.msgpack`` (only its parameters and normaliser: no environment is
built), ``config.json``, ``progress.csv``, ``training_curve.png`` and
``curriculum_cells.png`` (where the run has them), and writes ``DIR`` (default
``assets/policies/<RUN_DIR's name>``; in an existing folder these files are written over,
others such as a README kept): ``policy.msgpack``, ``config.json``,
``metrics.json`` (iteration, policy steps, training wall time, device, commit and date of the
checkpoint, and the last iteration's training statistics) and the figures. The
checkpoint's layout is ``TrainState``'s: its first leaves are the parameters (policy, value)
and the normaliser. A run with a privileged critic (``env.privileged_critic``) exports the
actor with the ``"state"`` part of its normaliser: the policy folder is the same as any other.
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib
import shutil
import sys

import flax.serialization
import jax
import jax.numpy as jnp

from kangaroo_mjx import policy as P
from kangaroo_mjx.envs.push_recovery import observation_size
from kangaroo_mjx.training import checkpoint
from kangaroo_mjx.training.ppo import actor_normalizer, observation_spec

LAST_ROW_KEYS = ("episode_return", "episode_length", "fell_rate", "self_collision_rate",
                 "steps_per_s", "pushes_per_episode")


def export(run_dir, out_dir) -> pathlib.Path:
    """Write the policy folder ``out_dir`` from the checkpoint in ``run_dir``.

    Raises:
      FileNotFoundError: if ``run_dir`` holds no checkpoint or config.json.
      ValueError: if the checkpoint's arrays do not fit the configuration's networks.
    """
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import losses as ppo_losses

    run_dir, out_dir = pathlib.Path(run_dir), pathlib.Path(out_dir)
    path = run_dir / checkpoint.STATE_FILE
    if not path.is_file() or not (run_dir / "config.json").is_file():
        raise FileNotFoundError(f"{run_dir} is not a run folder (it needs "
                                f"{checkpoint.STATE_FILE} and config.json)")
    cfg = json.loads((run_dir / "config.json").read_text())
    blob = flax.serialization.msgpack_restore(path.read_bytes())
    meta = json.loads(blob["meta"])
    env_cfg = cfg.get("env", {})
    obs_size = observation_size(env_cfg.get("privileged_critic", False),
                                env_cfg.get("action_mode", "direct"))
    networks = P._networks(obs_size, 3, cfg["ppo"])
    normalizer = running_statistics.init_state(observation_spec(obs_size))
    policy_params = networks.policy_network.init(jax.random.PRNGKey(0))
    value_params = networks.value_network.init(jax.random.PRNGKey(0))
    head = (ppo_losses.PPONetworkParams(policy=policy_params, value=value_params), normalizer)
    ref, treedef = jax.tree.flatten(head)
    leaves = [blob["leaves"][k] for k in sorted(blob["leaves"])][:len(ref)]
    if len(leaves) < len(ref) or any(a.shape != jnp.shape(r)
                                     for a, r in zip(leaves, ref, strict=True)):
        raise ValueError(f"{path}: its first arrays do not fit the networks of config.json")
    params, normalizer = jax.tree.unflatten(treedef, [jnp.asarray(a) for a in leaves])
    normalizer = actor_normalizer(normalizer)  # the policy acts on the actor's observation
    metrics = {k: meta.get(k) for k in ("iteration", "env_steps", "wall_s", "device", "commit",
                                        "date")}
    metrics["run"] = run_dir.name
    rows = _rows(run_dir / "progress.csv")
    if rows:
        last = rows[-1]
        metrics["last_iteration"] = {k: float(last[k]) for k in LAST_ROW_KEYS
                                     if last.get(k) not in (None, "")}
    P.save_policy(out_dir, normalizer, params.policy, cfg, metrics)
    for name in ("training_curve.png", "curriculum_cells.png"):
        if (run_dir / name).is_file():
            shutil.copyfile(run_dir / name, out_dir / name)
    return out_dir


def _rows(path):
    if not path.is_file():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kangaroo_mjx.training.export",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=pathlib.Path, help="a training run folder")
    ap.add_argument("--out", type=pathlib.Path, default=None,
                    help=f"policy folder to write (default {P.POLICY_DIR}/<RUN_DIR's name>)")
    a = ap.parse_args(argv)
    if a.out is None:
        a.out = P.POLICY_DIR / a.run_dir.resolve().name
    try:
        out = export(a.run_dir, a.out)
    except (FileNotFoundError, ValueError) as e:
        ap.error(str(e))
    print(f"policy written to {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
