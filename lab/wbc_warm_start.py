"""The WBC QP warm-started from the previous tick's active set (``qp_jax``'s ``active0``):
on how many robot-ticks it solves the QP without the interior point, how close its torques
lie to the cold solve's, and what the two solves cost at one batch size.

``--batch`` robots of the default setup's baseline walk from the stance keyframe for
``--walk-s`` (2 s), then each gets one push of U(200, 400) N for 0.1 s in a random direction
(``--seed``) 20 ms later, and walk on for ``--after-s`` (1 s), as in ``wbc_active_set.py``.
The controller drives the robots with its own (cold) solve, as always; beside it, every
tick solves the same QP again warm-started from the active set of that robot's cold solve at
the previous tick, and records whether the warm passes solved it (``QPResult.warm``), its
status and the largest difference of its joint torques from the cold solve's (compared where
both solved the QP). The three solves of a tick run one after another
(``lax.optimization_barrier``): side by side, the batched LAPACK calls of jaxlib 0.10 on the
CPU waited on each other for good (``kangaroo_mjx.cpu_batch``).

Reported for the unpushed walk (after its first 0.5 s) and the second after the onset, over
the robots not fallen: the share of robot-ticks the warm passes solve, the share of ticks on
which they solve every robot's QP (where a ``vmap``ed solve skips the interior point), the
torque difference (median, 99th percentile, largest) where they solve it, and the cold
solve's interior-point iterations on the robot-ticks they leave.

Then the time of one solve of a batch: the QPs of the last pushed tick with their previous
tick's active sets, cold (``wbc_jax.solve_wbc_qp``), warm (the batch's interior point runs
for the lanes the guess leaves), and warm with every lane's guess its own cold solution's
active set (no lane left: the warm passes alone, what a solve would pay per robot-tick were
the left lanes gathered into a smaller batch for the interior point); and the cold and the
warm-from-its-own-active-set solve of ``--time-batch`` keyframe robots' QPs. Median of 5
calls.

The default batch is 24: on the 2-core CPU (jaxlib 0.10.2) the rollout with its three solves
per tick stopped for good at 64 robots, with the barriers too (no CPU time spent after the
first minutes), and runs at 16 and 24 (without the barriers it did not finish at 16); at 24 the
27 x 27 Schur complements of a batch stay below the size where LAPACK splits a batched call
(``kangaroo_mjx.cpu_batch``). The batch solves alone run at 64.

Usage (repository root)::

    PYTHONPATH=. python lab/wbc_warm_start.py OUT.json [--batch 24] [--time-batch 64]
"""

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench_compile import keyframe_batch
from experiments.common import int_list, run_info, tile, timeit
from kangaroo_mjx import config as config_lib
from kangaroo_mjx import wbc_jax
from kangaroo_mjx.envs.pushes import Pushes
from lab.wbc_active_set import random_pushes


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--batch", type=int, default=24)
    ap.add_argument("--walk-s", type=float, default=2.0)
    ap.add_argument("--after-s", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time-batch", type=int_list("--time-batch", 1, 4096), default=[64])
    a = ap.parse_args(argv)
    B = a.batch
    sim = config_lib.resolve("default", []).sim(mode="baseline")
    ctl, wcfg = sim.ctl, sim.ctl.wbc_cfg
    s, v, _, _, qp0 = keyframe_batch(sim, B)

    def qp_of(s, v_ref):
        ctl_in, q_in, v_in = sim._controller_inputs(s)
        dyn, tgt = ctl.wbc_targets(ctl_in, q_in, v_in, v_ref, mode="baseline")
        return dyn, wbc_jax.build_wbc_qp(wcfg, dyn, tgt, ctl.tau_max)

    def tick(carry, v_ref, pushes):
        s, act_prev = carry
        ctl_in, q_in, v_in = sim._controller_inputs(s)
        ctl_new, tau, info = ctl.step(ctl_in, q_in, v_in, v_ref, s.flags.foot, mode="baseline")
        # the three solves one after another (module docstring)
        tau, s_in = jax.lax.optimization_barrier((tau, s))
        dyn, qp = qp_of(s_in, v_ref)
        cold = wbc_jax.solve_wbc_qp(wcfg, qp)
        cold, qp, act_prev = jax.lax.optimization_barrier((cold, qp, act_prev))
        warm = wbc_jax.solve_wbc_qp(wcfg, qp, act_prev)
        x_c = jnp.where(jnp.isfinite(cold.x), cold.x, 0.0)
        x_w = jnp.where(jnp.isfinite(warm.x), warm.x, 0.0)
        dtau = jnp.max(jnp.abs(wbc_jax.joint_torques(dyn, qp.G, x_w, ctl.tau_max)
                               - wbc_jax.joint_torques(dyn, qp.G, x_c, ctl.tau_max)))
        d_new, _ = sim._physics(s.data, tau, pushes, s.ctl.t_s, s.ctl.planner.yaw_rad)
        new = sim._events(s, d_new, sim.sensor(d_new), ctl_new, s.ctl.t_s + sim.dt_s)
        rec = (warm.warm, warm.status, dtau, cold.iterations, cold.status, s.fell)
        return (new, cold.active), rec

    def run(s, act, v, pushes, n):
        return jax.lax.scan(lambda c, _: tick(c, v, pushes), (s, act), None, length=n)

    run_b = jax.jit(jax.vmap(run, in_axes=(0, 0, 0, 0, None)), static_argnums=4)
    n_walk = int(round(a.walk_s / sim.dt_s))
    n_after = int(round(a.after_s / sim.dt_s))
    n, m = qp0.g.shape[-1], qp0.A.shape[-2]
    act0 = jnp.zeros((B, 2 * n + 2 * m), bool)
    (s, act), walk = run_b(s, act0, v, tile(Pushes.make([]), B), n_walk)
    pushes = random_pushes(B, float(np.asarray(s.data.time).ravel()[0]) + 0.02, a.seed)
    (s, act), after = run_b(s, act, v, pushes, n_after)

    def stats(rec, skip):
        ok, st_w, dtau, it_c, st_c, fell = (np.asarray(x)[:, skip:] for x in rec)  # [B, T]
        live = ~fell
        solved_w = ok & live & (st_c == 0)  # the torques compared where both solved the QP
        return dict(ticks=int(ok.shape[1]), live_lane_ticks=int(live.sum()),
                    warm_solved=float(solved_w.sum() / live.sum()),
                    batch_all_warm=float(np.all(ok | ~live, axis=0).mean()),
                    warm_lanes_left_per_tick=float((~ok & live).sum(0).mean()),
                    warm_status_solved=float((st_w[live] == 0).mean()),
                    warm_solved_cold_unsolved=int((ok & live & (st_c != 0)).sum()),
                    cold_status_solved=float((st_c[live] == 0).mean()),
                    dtau_Nm_median=float(np.median(dtau[solved_w])),
                    dtau_Nm_p99=float(np.percentile(dtau[solved_w], 99)),
                    dtau_Nm_max=float(dtau[solved_w].max()),
                    cold_iters_where_warm_left=float(it_c[~ok & live].mean())
                    if np.any(~ok & live) else None,
                    fallen_at_end=int(fell[:, -1].sum()))

    res = dict(unpushed=stats(walk, int(round(0.5 / sim.dt_s))), pushed=stats(after, 0))
    for k, r in res.items():
        print(k, json.dumps(r), flush=True)

    # one batch solve: the QPs of the robots' last state, their previous active sets
    _, qp = jax.jit(jax.vmap(qp_of))(s, v)
    cold_f = jax.jit(jax.vmap(lambda q: wbc_jax.solve_wbc_qp(wcfg, q)))
    warm_f = jax.jit(jax.vmap(lambda q, g: wbc_jax.solve_wbc_qp(wcfg, q, g)))
    own = cold_f(qp).active
    timing = dict(
        cold_ms=1e3 * timeit(cold_f, qp), warm_prev_ms=1e3 * timeit(warm_f, qp, act),
        warm_own_ms=1e3 * timeit(warm_f, qp, own),
        warm_prev_solved=int(np.asarray(warm_f(qp, act).warm).sum()),
        warm_own_solved=int(np.asarray(warm_f(qp, own).warm).sum()), batch=B)
    print("timing", json.dumps(timing), flush=True)
    # the keyframe robots' first QPs (every lane converges), warm from their own active sets
    keyframe = []
    for Bk in a.time_batch:
        qk = keyframe_batch(sim, Bk)[-1]
        own_k = cold_f(qk).active
        keyframe.append(dict(batch=Bk, cold_ms=1e3 * timeit(cold_f, qk),
                             warm_own_ms=1e3 * timeit(warm_f, qk, own_k),
                             warm_own_solved=int(np.asarray(warm_f(qk, own_k).warm).sum())))
        print("keyframe", json.dumps(keyframe[-1]), flush=True)
    cmd = "PYTHONPATH=. python lab/wbc_warm_start.py " + " ".join(
        sys.argv[1:] if argv is None else argv)
    with open(a.out, "w") as fh:
        json.dump(dict(run_info(command=cmd), batch=B, **res, timing=timing,
                       keyframe_timing=keyframe), fh, indent=1)


if __name__ == "__main__":
    main()
