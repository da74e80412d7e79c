"""How often the WBC QP's active set changes from one 1 ms tick to the next, per robot and
across a batch: what a warm-started active-set solve could save under ``vmap``.

The throughput issue's first lead is to warm-start the WBC QP from the previous tick's
solution, with an active-set method and the interior point as the fallback on lanes that do
not converge. Under ``vmap`` a batch pays for its slowest lane, so what matters is not only how
often one robot's active set changes but how often any robot's of the batch does.

``--batch`` robots of the default setup's baseline walk from the stance keyframe for
``--walk-s`` (2 s), then each gets one push of U(200, 400) N for 0.1 s in a random direction
(``--seed``) 20 ms later, and walk on for ``--after-s`` (1 s). Every tick records, per robot,
the WBC's solution and the interior-point iterations. The active set is read from the solution
(the QP's multipliers are not in ``WBCOutput``): a contact coefficient ``rho`` below
``--rho-tol-N`` (at its bound 0; the columns of a foot out of contact are held at 0) and a
joint torque within 0.1 % of its limit. Reported for the unpushed walk (after its first 0.5 s;
its robots are identical copies, so its batch figures are one robot's) and for the second
after the onset, over the robots not fallen:

  - ``lane_unchanged``: the share of (robot, tick) pairs whose active set equals the previous
    tick's;
  - ``batch_unchanged``: the share of ticks on which no robot's active set changed;
  - ``iters_mean`` and ``iters_batch_max``: the interior-point iterations per robot and tick,
    and the mean over ticks of the batch's largest (what a ``while`` loop under ``vmap`` runs).

Usage (repository root)::

    PYTHONPATH=. python lab/wbc_active_set.py OUT.json [--batch 64] [--rho-tol-N 0.01]
"""

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

from experiments.bench_compile import keyframe_batch
from experiments.common import run_info, tile
from kangaroo_mjx import config as config_lib
from kangaroo_mjx.envs.pushes import Pushes


def random_pushes(batch: int, t_onset_s: float, seed: int) -> Pushes:
    """One push per robot at ``t_onset_s`` [s]: U(200, 400) N for 0.1 s in a direction
    U(0, 360) deg, drawn from ``seed`` (leading axis [batch])."""
    rng = np.random.default_rng(seed)
    one = Pushes.make([(0.0, 0.0, 0.0)])
    return Pushes(force_N=jnp.asarray(rng.uniform(200.0, 400.0, batch)[:, None],
                                      one.force_N.dtype),
                  dir_deg=jnp.asarray(rng.uniform(0.0, 360.0, batch)[:, None],
                                      one.dir_deg.dtype),
                  t_onset_s=jnp.full((batch, 1), t_onset_s, one.t_onset_s.dtype))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--walk-s", type=float, default=2.0)
    ap.add_argument("--after-s", type=float, default=1.0)
    ap.add_argument("--rho-tol-N", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    B = a.batch
    sim = config_lib.resolve("default", []).sim(mode="baseline")
    ctl = sim.ctl
    s, v = keyframe_batch(sim, B)[:2]

    def tick(s, v_ref, pushes):  # WalkingSim.step's unshared path, keeping the WBC's output
        ctl_in, q_in, v_in = sim._controller_inputs(s)
        ctl_new, tau, info = ctl.step(ctl_in, q_in, v_in, v_ref, s.flags.foot, mode="baseline")
        d_new, _ = sim._physics(s.data, tau, pushes, s.ctl.t_s, s.ctl.planner.yaw_rad)
        new = sim._events(s, d_new, sim.sensor(d_new), ctl_new, s.ctl.t_s + sim.dt_s)
        w = info.wbc
        return new, (w.rho, w.tau, w.iterations, s.fell)

    def run(s, v, pushes, n):
        def body(st, _):
            return tick(st, v, pushes)
        return jax.lax.scan(body, s, None, length=n)

    run_b = jax.jit(jax.vmap(run, in_axes=(0, 0, 0, None)), static_argnums=3)
    n_walk = int(round(a.walk_s / sim.dt_s))
    n_after = int(round(a.after_s / sim.dt_s))
    none = tile(Pushes.make([]), B)
    s, walk = run_b(s, v, none, n_walk)
    pushes = random_pushes(B, float(np.asarray(s.data.time).ravel()[0]) + 0.02, a.seed)
    s, after = run_b(s, v, pushes, n_after)
    tau_max = np.asarray(ctl.tau_max)

    def stats(rec, skip):
        rho, tau, iters, fell = (np.asarray(x)[:, skip:] for x in rec)  # [B, T, ...]
        act = np.concatenate([rho < a.rho_tol_N, np.abs(tau) >= 0.999 * tau_max], axis=-1)
        same = np.all(act[:, 1:] == act[:, :-1], axis=-1)  # [B, T-1]
        live = ~fell[:, 1:]
        batch_same = np.all(same | ~live, axis=0)
        it = iters[:, 1:]
        return dict(ticks=int(same.shape[1]), live_lane_ticks=int(live.sum()),
                    lane_unchanged=float(same[live].mean()),
                    batch_unchanged=float(batch_same.mean()),
                    changed_lanes_per_tick=float((~same & live).sum(0).mean()),
                    iters_mean=float(it[live].mean()),
                    iters_batch_max=float(np.max(np.where(live, it, 0), axis=0).mean()),
                    fallen_at_end=int(fell[:, -1].sum()))

    res = dict(unpushed=stats(walk, int(round(0.5 / sim.dt_s))), pushed=stats(after, 0))
    for k, r in res.items():
        print(k, json.dumps(r), flush=True)
    cmd = "PYTHONPATH=. python lab/wbc_active_set.py " + " ".join(
        sys.argv[1:] if argv is None else argv)
    with open(a.out, "w") as fh:
        json.dump(dict(run_info(command=cmd), batch=B, rho_tol_N=a.rho_tol_N, **res), fh,
                  indent=1)


if __name__ == "__main__":
    main()
