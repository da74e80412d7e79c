"""The whole-body QPs of one pushed walk, tick by tick, solved by the JAX solver and by PIQP.

One robot walks from rest at ``--vref`` under the baseline controller with MuJoCo's C engine as
the physics (the loop of ``envs.runners.run_mujoco``), takes ``--push`` and runs for
``--seconds`` or until it falls. From ``--from-s`` on, every ``--every``-th tick's WBC QP
(``wbc_jax.build_wbc_qp`` of that tick's targets) is kept with what the controller's solve
returned (status, interior-point iterations, torques). Each kept QP is then solved again in
float64 by PIQP (``qp_reference.piqp_solve``, an independent solver), and the controller's
torques are compared with those of the PIQP solution (``tau = M_a qdd + h_a - G_a rho``,
clipped to the effort limits as the controller clips them).

Reported before and after the push onset: the ticks kept, the solver's iterations (mean and
largest), the ticks it did not report SOLVED, and the largest, 99th-percentile and median
torque difference to PIQP [Nm or N] over the ticks it solved. Ticks after the push include the
robot's fall, where the QPs are the hardest.

    python -m experiments.wbc_trace --push 300,0,3.05 --seconds 6 --out results/wbc_trace.json
"""

from __future__ import annotations

import argparse
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from experiments.common import run_info
from kangaroo_mjx import wbc_jax
from kangaroo_mjx.envs.pushes import Pushes, push_force_W
from kangaroo_mjx.envs.runners import mujoco_step
from kangaroo_mjx.envs.walking_sim import WalkingSim
from kangaroo_mjx.qp_reference import piqp_solve
from kangaroo_mjx.results_io import write_json_atomic

QP_FIELDS = ("H", "g", "lb", "ub", "A", "l", "u", "A_eq", "b_eq")


def parse_push(text: str):
    """``F,DIR,ONSET`` -> (force_N, dir_deg, onset_s), checked by ``Pushes.make``."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"--push must be FORCE_N,DIR_DEG,ONSET_S, got {text!r}")
    try:
        return tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--push must be three numbers, got {text!r}") from None


def record(sim: WalkingSim, push, seconds: float, v_ref: float, from_s: float, every: int):
    """Walk, push and keep the WBC QPs (numpy, one entry per kept tick)."""
    m = sim.m
    d = mujoco.MjData(m)
    q0, v0 = sim.keyframe_state()
    d.qpos[:], d.qvel[:] = q0, v0
    mujoco.mj_forward(m, d)
    ctl, dtype = sim.ctl, jnp.float32
    state = ctl.init(jnp.asarray(d.qpos, dtype), jnp.asarray(d.qvel, dtype))
    v_ref_W = jnp.asarray([v_ref, 0.0], dtype)
    pushes = Pushes.make([push])

    @jax.jit
    def tick(st, q, v, fc, t):
        dyn, tgt = ctl.wbc_targets(st, q, v, v_ref_W)
        qp = wbc_jax.build_wbc_qp(ctl.wbc_cfg, dyn, tgt, ctl.tau_max)
        st2, tau, info = ctl.step(st, q, v, v_ref_W, fc)
        f = push_force_W(pushes, t, st.planner.yaw_rad, sim.cfg.push_duration_s)
        return st2, tau, info.wbc, f, qp

    flags = sim.sensor.from_mujoco(d)
    keep = {k: [] for k in QP_FIELDS + ("t_s", "iterations", "status", "tau")}
    fall_s = None
    for i in range(int(round(seconds / sim.dt_s))):
        t = i * sim.dt_s
        state, tau, out, f, qp = tick(state, jnp.asarray(d.qpos, dtype),
                                      jnp.asarray(d.qvel, dtype), jnp.asarray(flags.foot),
                                      jnp.asarray(t, dtype))
        if t >= from_s - 1e-9 and i % every == 0:
            for k in QP_FIELDS:
                keep[k].append(np.asarray(getattr(qp, k), np.float64))
            keep["t_s"].append(t)
            keep["iterations"].append(int(out.iterations))
            keep["status"].append(int(out.status))
            keep["tau"].append(np.asarray(tau, np.float64))
        flags, fell, _ = mujoco_step(sim, d, np.asarray(tau), np.asarray(f))
        if fell:
            fall_s = t
            break
    return {k: np.asarray(v) for k, v in keep.items()}, fall_s


def torque_gap(rec) -> np.ndarray:
    """[ticks] largest |tau_controller - tau_PIQP| per kept tick [Nm or N]."""
    h_a = -(rec["l"] + rec["u"]) / 2  # l = -tau_max - h_a, u = tau_max - h_a
    tau_max = (rec["u"] - rec["l"]) / 2
    gap = np.empty(len(rec["t_s"]))
    for k in range(gap.size):
        x = piqp_solve(*(rec[f][k] for f in QP_FIELDS))
        tau = np.clip(rec["A"][k] @ x + h_a[k], -tau_max[k], tau_max[k])
        gap[k] = np.max(np.abs(tau - rec["tau"][k]))
    return gap


def summary(rec, gap, mask) -> dict:
    it, st = rec["iterations"][mask], rec["status"][mask]
    solved = gap[mask][st == 0]
    pct = (lambda q: float(np.percentile(solved, q))) if solved.size else (lambda q: None)
    return dict(ticks=int(mask.sum()), iterations_mean=float(it.mean()) if it.size else None,
                iterations_max=int(it.max()) if it.size else None,
                not_solved=int((st != 0).sum()), dtau_max=pct(100), dtau_p99=pct(99),
                dtau_median=pct(50))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--push", type=parse_push, default=(300.0, 0.0, 3.05),
                    help="FORCE_N,DIR_DEG,ONSET_S (default 300,0,3.05)")
    ap.add_argument("--seconds", type=float, default=6.0, help="simulated time [s]")
    ap.add_argument("--vref", type=float, default=0.3, help="walking speed [m/s]")
    ap.add_argument("--from-s", type=float, default=1.0, help="first tick kept [s]")
    ap.add_argument("--every", type=int, default=1, help="keep every N-th tick")
    ap.add_argument("--out", default="results/wbc_trace.json")
    a = ap.parse_args(argv)
    if not 0.0 < a.seconds <= 60.0:
        ap.error(f"--seconds must be in (0, 60], got {a.seconds}")
    if not 0.0 <= a.from_s < a.seconds:
        ap.error(f"--from-s must be in [0, --seconds), got {a.from_s}")
    if a.every < 1:
        ap.error(f"--every must be >= 1, got {a.every}")
    if not 0.0 <= a.vref <= 1.0:
        ap.error(f"--vref must be in [0, 1] m/s, got {a.vref}")
    try:
        Pushes.make([a.push])
    except ValueError as e:
        ap.error(f"--push: {e}")
    sim = WalkingSim()
    t0 = time.perf_counter()
    rec, fall_s = record(sim, a.push, a.seconds, a.vref, a.from_s, a.every)
    t_rec = time.perf_counter() - t0
    print(f"kept {len(rec['t_s'])} ticks in {t_rec:.0f} s; fell at "
          f"{'-' if fall_s is None else f'{fall_s:.3f} s'}; solving them with PIQP", flush=True)
    gap = torque_gap(rec)
    pre = rec["t_s"] < a.push[2]
    out = dict(info=run_info(), push=dict(force_N=a.push[0], dir_deg=a.push[1],
                                          onset_s=a.push[2]),
               vref_mps=a.vref, fell_at_s=fall_s, every=a.every,
               wbc=dict(qp_newton=sim.ctl.wbc_cfg.qp_newton, qp_loop=sim.ctl.wbc_cfg.qp_loop,
                        qp_max_iter=sim.ctl.wbc_cfg.qp_max_iter),
               before_push=summary(rec, gap, pre), after_push=summary(rec, gap, ~pre))
    for k in ("before_push", "after_push"):
        s = out[k]
        if s["dtau_max"] is None:
            print(f"{k}: {s['ticks']} ticks, none solved")
            continue
        print(f"{k}: {s['ticks']} ticks, iterations mean {s['iterations_mean']:.2f} max "
              f"{s['iterations_max']}, not solved {s['not_solved']}, |tau - tau_PIQP| max "
              f"{s['dtau_max']:.3g} p99 {s['dtau_p99']:.3g} median {s['dtau_median']:.3g}")
    write_json_atomic(a.out, out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
