"""Command line: simulate the controlled Kangaroo in MJX and report what happened.

Example::

    python -m kangaroo_mjx.simulate --mode baseline --seconds 20 --vref 0.3 \\
        --push 150,90,2.0 --json

``--push FORCE_N,DIR_DEG,T_S`` may be repeated: FORCE_N > 0 is the magnitude [N], DIR_DEG the
direction the force points in the robot's heading frame (0 = forward, 90 = left) [deg], T_S the
onset [s]; every push lasts ``--push-duration`` (0.1 s). ``--json`` prints one JSON object
(schema in ``RESULT_KEYS`` and ``PUSH_KEYS``); without it a short text summary is printed.
Progress lines go to stderr (``--quiet`` drops them). ``first_chunk_s`` is the wall time of
the first simulated chunk, the compile included. In parametrised mode, ``--f``, ``--r`` and
``--theta`` give the step parameters (eta-gated as in the paper; the QP's timing term off);
``--mode parametrised_qp`` keeps the QP's model-based timing adaptation on around them
(``controller.MODES``); ``--window T0,T1`` applies them only from T0 to T1 [s] and the nominal
ones (theta = 0) outside (``controller.StepSchedule``: how ``evaluation.headroom`` holds a
schedule after a push). ``--mode rl`` lets a trained policy choose them every 20 ms
(``policy.PolicyDriver``): ``--policy DIR``, by default ``policy.DEFAULT_POLICY``
(``assets/policies/ppo-parametrised-lp0``). The controller is the one of ``--setup``
(``config.PRESETS``; a policy's own with ``--mode rl``), with ``--set SECTION.KEY=VALUE``
overriding one of its settings (``config.apply_overrides``).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time

import jax
import jax.numpy as jnp

from kangaroo_mjx import config as config_lib
from kangaroo_mjx.controller import StepParams, StepSchedule
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.runners import ChunkRunner
from kangaroo_mjx.evaluation.metrics import summarize
from kangaroo_mjx.policy import DEFAULT_POLICY, Policy, PolicyDriver
from kangaroo_mjx.results_io import json_text

RESULT_KEYS = ("mode", "policy", "overrides", "seconds", "vref_mps", "fell", "fall_time_s",
               "self_collision", "collision_time_s", "mean_speed_mps", "max_lateral_dev_m",
               "lateral_drift_m", "pushes", "planner_qp_failures", "wbc_qp_failures",
               "sim_time_s", "wall_s", "first_chunk_s", "device")
PUSH_KEYS = ("force_N", "dir_deg", "t_s", "recovered", "recovery_time_s", "window_complete")


def _push_arg(text: str):
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(
            f"--push expects FORCE_N,DIR_DEG,T_S (three comma-separated numbers), got {text!r}")
    try:
        f, d, t = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--push values must be numbers, got {text!r}") from None
    if not (math.isfinite(f) and 0.0 < f <= 5000.0):
        raise argparse.ArgumentTypeError(f"--push FORCE_N must be in (0, 5000] N, got {f:g}")
    if not (math.isfinite(d) and -360.0 <= d <= 360.0):
        raise argparse.ArgumentTypeError(f"--push DIR_DEG must be in [-360, 360] deg, got {d:g}")
    if not (math.isfinite(t) and t >= 0.0):
        raise argparse.ArgumentTypeError(f"--push T_S must be >= 0 s, got {t:g}")
    return (f, d, t)


def _window_arg(text: str):
    try:
        t0, t1 = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--window expects T0,T1 (two numbers), got {text!r}"
                                         ) from None
    if not (math.isfinite(t0) and math.isfinite(t1) and 0.0 <= t0 < t1):
        raise argparse.ArgumentTypeError(f"--window needs 0 <= T0 < T1, got {text!r}")
    return (t0, t1)


def _ranged(name, lo, hi, unit=""):
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise argparse.ArgumentTypeError(f"{name} must be in [{lo:g}, {hi:g}]{unit}, "
                                             f"got {v:g}")
        return v
    return parse


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m kangaroo_mjx.simulate",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--mode", choices=("baseline", "parametrised", "parametrised_qp", "rl"),
                   default="baseline")
    p.add_argument("--policy", default=None, metavar="DIR",
                   help="--mode rl: policy folder (default: "
                        "assets/policies/ppo-parametrised-lp0)")
    p.add_argument("--seconds", type=_ranged("--seconds", 0.01, 600.0, " s"), default=5.0,
                   help="simulated time [s]")
    p.add_argument("--vref", type=_ranged("--vref", -1.0, 1.0, " m/s"), default=0.3,
                   help="forward reference speed [m/s]")
    p.add_argument("--push", type=_push_arg, action="append", default=[],
                   metavar="FORCE_N,DIR_DEG,T_S", help="a push on the torso (repeatable)")
    p.add_argument("--push-duration", type=_ranged("--push-duration", 0.001, 2.0, " s"),
                   default=0.1, help="duration of every push [s]")
    p.add_argument("--f", type=_ranged("--f", 0.1, 20.0, " Hz"), default=None,
                   help="parametrised modes: step frequency [Hz], within the planner's "
                        "[f_min_hz, f_max_hz]")
    p.add_argument("--r", type=_ranged("--r", 0.01, 0.99), default=None,
                   help="parametrised modes: single-support ratio, within the planner's "
                        "[r_ss_min, r_ss_max]")
    p.add_argument("--theta", type=_ranged("--theta", -90.0, 90.0, " deg"), default=0.0,
                   help="parametrised modes: region angle [deg]")
    p.add_argument("--window", type=_window_arg, default=None, metavar="T0,T1",
                   help="parametrised modes: apply --f, --r, --theta only in [T0, T1) [s]")
    p.add_argument("--setup", default="default", choices=tuple(config_lib.PRESETS),
                   help="the controller settings (config.PRESETS)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one controller setting (repeatable)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    fixed = args.mode in ("parametrised", "parametrised_qp")
    if not fixed and (args.f is not None or args.r is not None or args.theta
                      or args.window is not None):
        parser.error("--f, --r, --theta and --window apply only with --mode parametrised or "
                     "parametrised_qp")
    if args.mode != "rl" and args.policy is not None:
        parser.error("--policy applies only with --mode rl")
    max_pushes = max(4, len(args.push))
    if len(args.push) > 64:
        parser.error(f"--push: at most 64 pushes, got {len(args.push)}")

    # progress lines (the runner's logger) go to stderr, so stdout holds only the result
    # (only the package's own INFO lines: MJX and JAX log device notes at INFO)
    logging.basicConfig(level=logging.WARNING, format="%(message)s", stream=sys.stderr)
    logging.getLogger("kangaroo_mjx").setLevel(logging.WARNING if args.quiet else logging.INFO)
    pol = None
    sim_kw = dict(push_duration_s=args.push_duration, max_pushes=max_pushes)
    try:
        if args.mode == "rl":
            pol = Policy.load(args.policy or DEFAULT_POLICY)
            if args.set:
                pol = pol.with_setup(config_lib.apply_overrides(pol.setup, args.set))
            sim = pol.make_sim(**sim_kw)
        else:
            sim = config_lib.resolve(args.setup, args.set).sim(mode=args.mode, **sim_kw)
    except (FileNotFoundError, ValueError) as e:
        parser.error(str(e))
    cfg = sim.cfg
    pcfg = sim.ctl.planner_cfg
    params = None
    if args.f is not None and not pcfg.f_min_hz <= args.f <= pcfg.f_max_hz:
        parser.error(f"--f must lie in the planner's [{pcfg.f_min_hz:g}, {pcfg.f_max_hz:g}] Hz "
                     f"(planner.f_min_hz, planner.f_max_hz), got {args.f:g}")
    if args.r is not None and not pcfg.r_ss_min <= args.r <= pcfg.r_ss_max:
        parser.error(f"--r must lie in the planner's [{pcfg.r_ss_min:g}, {pcfg.r_ss_max:g}] "
                     f"(planner.r_ss_min, planner.r_ss_max), got {args.r:g}")
    if fixed:
        params = StepParams(
            f_hz=jnp.asarray(pcfg.f_nom_hz if args.f is None else args.f, jnp.float32),
            r_ss=jnp.asarray(pcfg.r_ss_nom if args.r is None else args.r, jnp.float32),
            theta_rad=jnp.asarray(math.radians(args.theta), jnp.float32))
        if args.window is not None:
            t0, t1 = (jnp.asarray(t, jnp.float32) for t in args.window)
            params = StepSchedule(f_hz=params.f_hz, r_ss=params.r_ss,
                                  theta_rad=params.theta_rad, t_start_s=t0, t_end_s=t1)
    pushes = Pushes.make(args.push, max_pushes=max_pushes)
    v_ref = jnp.asarray([args.vref, 0.0], jnp.float32)
    driver = PolicyDriver(sim, pol) if pol is not None else None
    runner = ChunkRunner(sim, chunk_s=min(1.0, args.seconds), driver=driver)
    t0 = time.perf_counter()
    s0 = sim.reset() if driver is None else driver.init(sim.reset())
    s, log, timing = runner.run(s0, args.seconds, v_ref, pushes, params, label="simulate")
    out = summarize(log, args.push, cfg, v_ref_W=(args.vref, 0.0))
    out.update(mode=args.mode, policy=str(pol.path) if pol else None, overrides=args.set,
               seconds=args.seconds,
               vref_mps=args.vref,
               wall_s=time.perf_counter() - t0, first_chunk_s=timing["first_chunk_s"],
               device=str(jax.devices()[0].platform))
    out = {k: out[k] for k in RESULT_KEYS}
    if args.json:
        print(json_text(out))
    else:
        speed = ("n/a (run too short)" if out["mean_speed_mps"] is None
                 else f"{out['mean_speed_mps']:.3f} m/s")
        print(f"mode {args.mode}, {args.seconds:g} s at v_ref {args.vref:g} m/s: "
              f"{'FELL at {:.2f} s'.format(out['fall_time_s']) if out['fell'] else 'no fall'}, "
              f"self-collision {'yes' if out['self_collision'] else 'no'}, "
              f"mean speed {speed}, "
              f"max lateral deviation {out['max_lateral_dev_m']:.3f} m")
        for p in out["pushes"]:
            rt = p["recovery_time_s"]
            print(f"  push {p['force_N']:g} N toward {p['dir_deg']:g} deg at {p['t_s']:g} s: "
                  + (f"recovered in {rt:.2f} s" if p["recovered"] else "not recovered"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
