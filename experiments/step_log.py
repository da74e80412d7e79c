"""The footsteps of one pushed walk, step by step: where each step landed against the region's
bounds, how long it took, and how far the DCM had run past the new stance foot.

One robot walks from rest at ``--vref``, takes ``--push`` and is simulated for ``--seconds``
(MJX, the baseline controller, or a parametrised mode with fixed ``--f --r --theta``). At every
touchdown (single -> double support) one line gives, in the world frame (the robot walks along
+x, yaw stays within a few degrees until a fall):

  - ``t_s``: the touchdown time [s]; ``T_ss_s``: the single support just ended, ``T_ds_s``:
    the double support that follows [s];
  - ``step_x_m``, ``step_y_m``: the new stance foot relative to the old one [m] (the region's
    bounds: x in [step_x_min_m, step_x_max_m], |y| in [step_y_in_m, step_y_out_m] on the swing
    side, ``PlannerConfig``);
  - ``dcm_x_m``, ``dcm_y_m``: the measured DCM relative to the new stance foot [m];
  - ``capture_x_m``, ``capture_y_m``: the largest DCM offset that steps of the region's
    largest length, each taking T = T_ss + T_ds, can hold: L / (e^(omega T) - 1) for the linear
    inverted pendulum (omega = sqrt(g / z_com)), with L = step_x_max_m forward and
    step_y_out_m minus the nominal step width sideways.

    python -m experiments.step_log --push 300,0,3.05 --seconds 6 [--mode parametrised
        --f 2.4 --r 0.8 --theta -45] [--out FILE.json]

``--out FILE.json`` also writes the table as JSON.
"""

from __future__ import annotations

import argparse
import math
import sys

import jax.numpy as jnp
import numpy as np

from experiments.common import run_info, setup_logging
from experiments.demo_walk import push_demo_args
from kangaroo_mjx.controller import StepParams
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.runners import ChunkRunner
from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim
from kangaroo_mjx.results_io import write_json_atomic


def step_table(log, pcfg) -> list:
    """One dict per touchdown of a one-robot log (numpy TickLog with a leading time axis)."""
    t = np.asarray(log.t_s)
    ss = np.asarray(log.in_ss).astype(bool)
    st = np.asarray(log.p_stance_W)
    xi = np.asarray(log.xi_W)
    fell = np.asarray(log.fell).astype(bool)
    end = int(np.argmax(fell)) if fell.any() else t.size
    omega = math.sqrt(pcfg.gravity_mps2 / pcfg.com_height_m)
    lifts = [i for i in range(1, end) if ss[i] and not ss[i - 1]]
    downs = [i for i in range(1, end - 1) if ss[i - 1] and not ss[i]]
    rows = []
    for i in downs:
        before = [j for j in lifts if j < i]
        after = [j for j in lifts if j > i]
        if not before:
            continue
        T_ss = float(t[i] - t[before[-1]])
        # the double support that follows, measured (the nominal one if the run ends in it)
        T_ds = float(t[after[0]] - t[i]) if after else (1.0 - pcfg.r_ss_nom) / pcfg.f_nom_hz
        grow = math.exp(omega * (T_ss + T_ds)) - 1.0
        new, old = st[i + 1], st[i - 1]  # the planner's stance foot after / before
        rows.append(dict(
            t_s=float(t[i]), T_ss_s=T_ss, T_ds_s=T_ds, step_x_m=float(new[0] - old[0]),
            step_y_m=float(new[1] - old[1]), dcm_x_m=float(xi[i, 0] - new[0]),
            dcm_y_m=float(xi[i, 1] - new[1]), capture_x_m=pcfg.step_x_max_m / grow,
            capture_y_m=(pcfg.step_y_out_m - pcfg.step_width_m) / grow))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.step_log",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", choices=("baseline", "parametrised", "parametrised_qp"),
                    default="baseline")
    ap.add_argument("--f", type=float, default=None, help="parametrised modes: f [Hz]")
    ap.add_argument("--r", type=float, default=None, help="parametrised modes: r")
    ap.add_argument("--theta", type=float, default=0.0, help="parametrised modes: theta [deg]")
    a = push_demo_args(ap, argv, "300,0,3.05")
    setup_logging(quiet=True)
    sim = WalkingSim(cfg=SimConfig(mode=a.mode, max_pushes=1, log_every=1))
    pcfg = sim.ctl.planner_cfg
    params = None
    if a.mode != "baseline":
        f = pcfg.f_nom_hz if a.f is None else a.f
        r = pcfg.r_ss_nom if a.r is None else a.r
        if not pcfg.f_min_hz <= f <= pcfg.f_max_hz or not pcfg.r_ss_min <= r <= pcfg.r_ss_max \
                or not -90 <= a.theta <= 90:
            ap.error(f"--f must be in [{pcfg.f_min_hz}, {pcfg.f_max_hz}] Hz, --r in "
                     f"[{pcfg.r_ss_min}, {pcfg.r_ss_max}], --theta in [-90, 90] deg")
        params = StepParams(f_hz=jnp.asarray(f), r_ss=jnp.asarray(r),
                            theta_rad=jnp.asarray(math.radians(a.theta)))
    _, log, _ = ChunkRunner(sim, chunk_s=1.0).run(
        sim.reset(), a.seconds, jnp.asarray([a.vref, 0.0]), Pushes.make([a.push_tuple], 1),
        params, label="step_log")
    fell = np.asarray(log.fell).astype(bool)
    rows = step_table(log, pcfg)
    print(f"{a.mode}, push {a.push}: "
          + (f"fell at {float(np.asarray(log.t_s)[np.argmax(fell)]):.2f} s" if fell.any()
             else "no fall"))
    print("  t [s]  T_ss, T_ds [s]  step x, y [m]    DCM - stance x, y [m]   capture x, y [m]")
    for r in rows:
        print(f"  {r['t_s']:5.2f}  {r['T_ss_s']:5.3f} {r['T_ds_s']:5.3f}  "
              f"{r['step_x_m']:6.3f} {r['step_y_m']:6.3f}"
              f"    {r['dcm_x_m']:6.3f} {r['dcm_y_m']:6.3f}          {r['capture_x_m']:5.3f} "
              f"{r['capture_y_m']:5.3f}")
    out = dict(run_info(), mode=a.mode, push=list(a.push_tuple), fell=bool(fell.any()),
               steps=rows, bounds=dict(step_x_max_m=pcfg.step_x_max_m,
                                       step_y_in_m=pcfg.step_y_in_m,
                                       step_y_out_m=pcfg.step_y_out_m,
                                       T_ss_min_s=pcfg.T_ss_min_s),
               command="python -m experiments.step_log "
               + " ".join(sys.argv[1:] if argv is None else argv))
    if a.out.suffix == ".json":
        write_json_atomic(a.out, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
