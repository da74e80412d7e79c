"""Benchmark: where one PPO iteration's time goes, at several batch sizes (GPU or CPU).

Usage::

    python -m experiments.bench_ppo [--sizes 4096,8192,16384] [--preset gpu]
        [--repeats 3] [--out results/bench_ppo.json] [--set SECTION.KEY=VALUE ...]

For each number of environments B (``ppo.num_envs``; ``batch_size`` set so that an iteration
is two unrolls of every environment, as the gpu preset's), in one process on one device, with
the preset's environment (pushes on, the state bank recorded once at the start). A fresh start
has every environment walking unpushed (the first push comes 0.5-2 s into an episode), which
is cheaper than training's steady state of pushed, falling and restarted robots, so
``--settle N`` iterations (default 3) are run first, untimed, and every part is timed from the
state they reach:

  - ``env_only``: the unroll's environment steps alone (``ppo._TrainingEnv.step`` with the
    zero action, auto-resets included), the same number of steps as an iteration collects;
  - ``unroll``: the iteration's unrolls (policy inference, environment steps, the extras
    Brax's ``generate_unroll`` keeps);
  - ``update``: the normaliser update and the SGD passes on one iteration's data;
  - ``iteration``: ``PPOTrainer.iteration`` as training calls it, plus the metrics' copy to the
    host.

Each part is one jitted call, timed as the median of ``--repeats`` calls after ``--warmups``
calls (blocking on the output); its first call (the compile) is reported apart.
``policy_steps_per_s`` is the iteration's steps over its time, ``env_only_steps_per_s`` the
same steps over the environment-only time, and ``ratio`` their quotient (goal: >= 0.8).
"""

from __future__ import annotations

import argparse
import logging
import pathlib
import sys
import time

import jax
import jax.numpy as jnp

from experiments.common import first_call, int_list, run_info, setup_logging, timeit
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.training import train as train_cli

# under the package's logger name, so that setup_logging shows the progress lines
log = logging.getLogger("kangaroo_mjx.bench_ppo")


def profile(cfg: dict, repeats: int, warmups: int, bank_dir=None, settle: int = 3,
            build_fn=train_cli.build, on_part=None) -> dict:
    """The timings of one configuration (module docstring); the state bank is cached in
    ``bank_dir`` (``train.build``), so several sizes record it once. ``build_fn(cfg,
    bank_dir) -> (env, trainer)`` builds the trainer (``train.build``; tests pass a toy's);
    ``on_part(out)`` is called with the timings so far after each part (progress, partial
    results). The unroll and the update are the trainer's own (``PPOTrainer._collect`` and
    ``_update``, which its iteration composes)."""
    if settle < 1:
        raise ValueError(f"settle must be >= 1 (the first iteration compiles), got {settle}")
    if repeats < 1 or warmups < 0:
        raise ValueError(f"repeats must be >= 1 and warmups >= 0, got {repeats}, {warmups}")
    t0 = time.perf_counter()
    env, trainer = build_fn(cfg, bank_dir)
    t_build = time.perf_counter() - t0
    c = trainer.cfg
    t0 = time.perf_counter()
    ts = jax.block_until_ready(trainer.init())
    t_init = time.perf_counter() - t0
    n_unrolls = c.batch_size * c.num_minibatches // c.num_envs
    n_steps = n_unrolls * c.unroll_length
    tenv = trainer.env

    @jax.jit
    def env_only(state):
        a = jnp.zeros((c.num_envs, tenv.action_size), jnp.result_type(float))

        def one(st, _):
            return tenv.step(st, a), None

        return jax.lax.scan(one, state, None, length=n_steps)[0]

    @jax.jit
    def unroll(ts):
        return trainer._collect(ts, ts.key)

    @jax.jit
    def update(ts, data):  # every output, so that XLA prunes nothing the iteration computes
        return trainer._update(ts, data, ts.key)

    def iteration(ts):
        ts2, m = trainer.iteration(ts)
        return ts2, jax.device_get(m)

    out = dict(num_envs=c.num_envs, steps_per_iteration=c.steps_per_iteration,
               build_s=t_build, init_s=t_init, settle_iterations=settle)

    def done(part):
        log.info("B=%d: %s done (%s)", c.num_envs, part, ", ".join(
            f"{k} {v:.3g}" for k, v in out.items() if k.startswith(part)))
        if on_part is not None:
            on_part(out)

    out["iteration_compile_s"], (ts, _) = first_call(iteration, ts)
    t0 = time.perf_counter()
    for _ in range(settle - 1):
        ts, _ = iteration(ts)
    out["settle_s"] = time.perf_counter() - t0
    done("settle")
    out["env_only_compile_s"], _ = first_call(env_only, ts.env_state)
    out["env_only_s"] = timeit(env_only, ts.env_state, repeats=repeats, warmups=warmups)
    done("env_only")
    out["unroll_compile_s"], (_, data) = first_call(unroll, ts)
    out["unroll_s"] = timeit(unroll, ts, repeats=repeats, warmups=warmups)
    done("unroll")
    out["update_compile_s"], _ = first_call(update, ts, data)
    out["update_s"] = timeit(update, ts, data, repeats=repeats, warmups=warmups)
    done("update")
    out["iteration_s"] = timeit(iteration, ts, repeats=repeats, warmups=warmups)
    n = c.steps_per_iteration
    out["policy_steps_per_s"] = n / out["iteration_s"]
    out["env_only_steps_per_s"] = n / out["env_only_s"]
    out["ratio"] = out["env_only_s"] / out["iteration_s"]
    out["rest_of_unroll_s"] = out["unroll_s"] - out["env_only_s"]
    out["rest_of_iteration_s"] = out["iteration_s"] - out["unroll_s"] - out["update_s"]
    done("iteration")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int_list("--sizes", 1, 1 << 20), default=[4096, 8192, 16384])
    ap.add_argument("--preset", default="gpu", choices=tuple(train_cli.PRESETS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--warmups", type=int, default=2,
                    help="calls after the first (compiling) one before the timed ones")
    ap.add_argument("--settle", type=int, default=3,
                    help="untimed iterations first (the first compiles), so the timed parts "
                         "start from training's steady state")
    ap.add_argument("--bank-dir", type=pathlib.Path, default=None,
                    help="folder that caches the state bank between sizes and runs")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/bench_ppo.json"))
    a = ap.parse_args(argv)
    if not 1 <= a.repeats <= 100:
        ap.error(f"--repeats must be in [1, 100], got {a.repeats}")
    if a.warmups < 0 or a.settle < 1:
        ap.error(f"--warmups must be >= 0 and --settle >= 1, got {a.warmups}, {a.settle}")
    setup_logging()
    res = run_info(preset=a.preset, overrides=a.set, sizes={})
    for B in a.sizes:
        try:
            cfg = train_cli.resolve_config(a.preset, list(a.set) + [
                f"ppo.num_envs={B}", f"ppo.batch_size={2 * B // 8 if B >= 8 else 2 * B}",
                f"ppo.num_minibatches={8 if B >= 8 else 1}"])
        except ValueError as e:
            ap.error(str(e))

        def partial(out, B=B):
            res["sizes"][str(B)] = dict(out, partial=True)
            write_json_atomic(a.out, res)

        r = profile(cfg, a.repeats, a.warmups, a.bank_dir, a.settle, on_part=partial)
        res["sizes"][str(B)] = r
        print(f"B={B}: iteration {r['iteration_s']:.2f} s ({r['policy_steps_per_s']:.0f} steps/s), "
              f"env only {r['env_only_s']:.2f} s ({r['env_only_steps_per_s']:.0f} steps/s, "
              f"ratio {r['ratio']:.2f}), unroll {r['unroll_s']:.2f} s, update "
              f"{r['update_s']:.3f} s; compiles: env {r['env_only_compile_s']:.0f} s, "
              f"iteration {r['iteration_compile_s']:.0f} s", flush=True)
        write_json_atomic(a.out, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
