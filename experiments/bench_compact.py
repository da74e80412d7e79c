"""Benchmark: training-distribution episodes with and without the ended ones leaving the batch.

Usage::

    python -m experiments.bench_compact [--episodes 128] [--seconds 6] [--bank FILE]
        [--repeats 1] [--out results/bench_compact.json]

Runs ``experiments.train_episodes.run_episodes`` on the same baseline episodes (pushes of
200-400 N every 1.5 s, ``PushRecoveryEnv``, the state bank of ``--bank`` or one recorded here),
in one process, after one untimed chunk at the full batch (its compile): first with every
episode kept in the batch to the end, then with the ended ones leaving it (``compact``),
``--repeats`` times each, alternating. Reported: each run's wall time (the compiles of the
smaller batches the compaction reaches included, once per run unless a persistent compilation
cache holds them), the ratio of the medians, the batch sizes gone
through, and how many episodes end with the same figures (end step, contact step, fall,
self-collision, pushes) in both: all of them on the CPU, where the batch keeps groups of the
same size.
"""

from __future__ import annotations

import argparse
import logging
import pathlib
import time

import jax
import numpy as np

from experiments.common import run_info, setup_logging
from experiments.train_episodes import (
    EPISODE_FIELDS,
    add_episode_args,
    check_episode_args,
    episode_bank,
    run_episodes,
)
from kangaroo_mjx.results_io import write_json_atomic

log = logging.getLogger("kangaroo_mjx.experiments.bench_compact")


def main(argv=None) -> int:
    import jax.numpy as jnp

    from kangaroo_mjx.envs.push_recovery import PushRecoveryConfig, PushRecoveryEnv
    from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim
    from kangaroo_mjx.training.train import resolve_config

    ap = argparse.ArgumentParser(prog="python -m experiments.bench_compact",
                                 description=__doc__.split("\n\n")[0])
    add_episode_args(ap, episodes=128, seconds=6.0)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/bench_compact.json"))
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    check_episode_args(ap, a)
    if not 1 <= a.repeats <= 20:
        ap.error(f"--repeats must be in [1, 20], got {a.repeats}")
    setup_logging(a.quiet)
    base = WalkingSim(cfg=SimConfig(mode="baseline"))
    cfg = PushRecoveryConfig()
    bank, bank_cfg = episode_bank(ap, a.bank, base, resolve_config("cpu", [])["bank"],
                                  cfg.v_ref_mps)
    env = PushRecoveryEnv(base, bank, cfg)
    n_steps = int(round(a.seconds / (cfg.ticks_per_step * base.dt_s)))
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.episodes)
    act = lambda obs: jnp.zeros(3, obs.dtype)  # noqa: E731  (the baseline ignores it)
    # untimed: one chunk at the full batch, so that neither timed run pays its compile
    run_episodes(env, act, keys, 50, label="warm-up", compact=False)
    runs = {False: [], True: []}
    for _ in range(a.repeats):
        for compact in (False, True):
            t0 = time.perf_counter()
            r = run_episodes(env, act, keys, n_steps, label=f"compact={compact}",
                             compact=compact)
            runs[compact].append((time.perf_counter() - t0, r))
    t_full = float(np.median([t for t, _ in runs[False]]))
    t_comp = float(np.median([t for t, _ in runs[True]]))
    r0, r1 = runs[False][0][1], runs[True][0][1]
    same = np.ones(a.episodes, bool)
    for k in EPISODE_FIELDS:
        same &= np.asarray(r0[k]) == np.asarray(r1[k])
    sizes = sorted(set(r1["batch_sizes"]), reverse=True)
    out = run_info(bench="compact", episodes=a.episodes, seconds=a.seconds, seed=a.seed,
                   repeats=a.repeats, bank=bank_cfg,
                   wall_full_s=[round(t, 1) for t, _ in runs[False]],
                   wall_compact_s=[round(t, 1) for t, _ in runs[True]],
                   speedup=round(t_full / t_comp, 2), batch_sizes_compact=sizes,
                   episodes_same=int(same.sum()),
                   mean_end_s=round(float(np.mean(r1["end_step"])) * cfg.ticks_per_step
                                    * base.dt_s, 3))
    log.info("full batch %.0f s, compacted %.0f s: %.2fx; batches %s; %d of %d episodes the "
             "same", t_full, t_comp, t_full / t_comp, sizes, same.sum(), a.episodes)
    write_json_atomic(a.out, out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
