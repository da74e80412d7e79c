"""Where the legs touch: the first leg-vs-leg contact of each pushed robot, with its geoms and
the feet's positions at that moment.

Usage::

    python -m experiments.leg_contacts [--method baseline | rule | POLICY_DIR]
        [--forces 150,250,350] [--directions 8] [--onsets 3.05,3.35] [--vref 0.3]
        [--rule KEY=VALUE ...] [--controller KEY=VALUE ...] [--wbc KEY=VALUE ...]
        [--out results/leg_contacts.json]

The pushes are every combination of ``--forces`` [N], ``--directions`` directions evenly over
360 deg (heading frame, 0 forward, 90 left) and ``--onsets`` [s], one robot each, pushed once
for 0.1 s. As ``evaluate --start branch``: one unpushed walk at ``--vref`` is recorded, every
robot starts from its state at (or just before) its onset and runs 3 s. ``--method`` is the
baseline, ``region_rule.CaptureRegionRule`` (``--rule`` sets ``RegionRuleConfig`` fields) or
a policy folder. ``--controller`` sets ``controller.ControllerConfig`` fields over the
method's own (the training defaults for the rule, the controller's defaults for the
baseline; a policy folder keeps its own), e.g. ``--controller swing_cross_apex_m=0.12``;
``--wbc`` sets ``wbc_jax.WBCConfig`` fields over the model's defaults in the same way, e.g.
``--wbc qp_max_iter=100``.

The simulation is MJX, batched. The contact itself is found afterwards: the log sample
(every 10 ticks) where the latched ``self_collision`` flag first turns on, and the samples
around it, are replayed in plain MuJoCo (``mj_forward`` at the logged ``qpos``) and the first
one with a leg-vs-leg contact pair within 3 mm gives the geoms (the flag turned on at one of
the 10 ticks before that sample). At that sample the record gives, in the heading frame of
the base relative to the stance foot's sole with y toward the swing foot's side: the swing
sole's position [m] (x, y, and its height z above the floor), the planned footstep 1 [m],
and the applied region angle theta [deg]; ``wbc_failed`` counts the log samples among the
``WBC_WINDOW`` (0.1 s) up to the flag's first sample in which the WBC QP did not solve (where
the leg-clearance rows are on, a contact with every solve converged means the rows were not
enough; one after failed solves, that the WBC could not hold them).

Output (``--out``): the run header, the settings, one record per robot (``force_N``,
``direction_deg``, ``onset_s``, ``fell``, ``fall_dt_s`` (the fall's time after the onset
[s], to the log sample; null if none), ``wbc_failed_frac`` (the fraction of the log samples
from the onset to the fall or the end in which the WBC QP did not solve), ``leg_contact``,
and for a contact ``contact`` with ``dt_s`` after the onset, ``in_ss``, ``geoms``,
``swing_sole_m``, ``footstep_m``, ``theta_deg``, ``wbc_failed``) and ``summary``: counts of
falls, contacts, robots with neither, contacts before a fall (``contact_then_fell``), contacts
after a failed WBC solve (``contact_after_wbc_fail``), the mean ``wbc_failed_frac`` of the
robots that touched, that fell without touching and that did neither
(``wbc_failed_frac_mean``), and of each geom pair among the first contacts. A progress line
per simulated second.
"""

from __future__ import annotations

import argparse
import collections
import logging
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from experiments.common import float_list, run_info, setup_logging
from kangaroo_mjx.frames import rot2d
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.validation import key_values

log = logging.getLogger("kangaroo_mjx.experiments.leg_contacts")

SEARCH_TOL_M = 0.003  # contact distance that counts when replaying a logged sample
WBC_WINDOW = 10  # log samples up to the contact's whose WBC solve is looked at (0.1 s)


def push_rows(forces, n_directions: int, onsets) -> np.ndarray:
    """[N, 3] (force_N, direction_deg, onset_s): every combination, forces outermost."""
    dirs = [360.0 * k / n_directions for k in range(n_directions)]
    return np.array([(f, d, o) for f in forces for d in dirs for o in onsets], float)


def add_push_args(ap) -> None:
    """The pushes' and the method's arguments (``--forces``, ``--directions``, ``--onsets``,
    ``--vref``, ``--rule``, ``--controller``), shared with ``experiments.contact_qps``."""
    ap.add_argument("--forces", type=float_list("--forces", 0.0, 2000.0),
                    default=[150.0, 250.0, 350.0], help="push forces [N]")
    ap.add_argument("--directions", type=int, default=8, help="directions over 360 deg")
    ap.add_argument("--onsets", type=float_list("--onsets", 0.5, 60.0), default=[3.05, 3.35],
                    help="push onsets [s]")
    ap.add_argument("--vref", type=float, default=0.3, help="walking speed [m/s]")
    ap.add_argument("--rule", nargs="*", default=[], metavar="KEY=VALUE",
                    help="RegionRuleConfig fields (--method rule)")
    ap.add_argument("--controller", nargs="*", default=[], metavar="KEY=VALUE",
                    help="ControllerConfig fields over the method's own")


def check_push_args(ap, a) -> None:
    """``ap.error`` for a bad ``--directions``, ``--vref`` or a ``--rule`` without the rule."""
    if not 1 <= a.directions <= 360:
        ap.error(f"--directions must be in [1, 360], got {a.directions}")
    if not 0.0 <= a.vref <= 1.0:
        ap.error(f"--vref must be in [0, 1] m/s, got {a.vref:g}")
    if a.rule and a.method != "rule":
        ap.error("--rule applies only with --method rule")


def pushed_start(sim, driver, a, window_s: float):
    """The pushed robots' start (module docstring): one unpushed walk at ``a.vref`` recorded,
    each robot branched from it at its onset.

    Returns:
      (rows [B, 3] (force_N, direction_deg, onset_s), the batched start state (a
      ``PolicyCarry`` with a driver), the seconds to run, the ``Pushes`` [B], v_ref_W [2]).
    """
    from kangaroo_mjx.envs.pushes import Pushes
    from kangaroo_mjx.evaluate import BRANCH_EVERY_S, branch_from, record_walk

    rows = push_rows(a.forces, a.directions, a.onsets)
    v_ref = jnp.asarray([a.vref, 0.0], jnp.result_type(float))
    wt, ws, _ = record_walk(sim, driver, v_ref, float(rows[:, 2].max()) + 1e-6,
                            t_from_s=max(float(rows[:, 2].min()) - BRANCH_EVERY_S, 0.0))
    s, seconds = branch_from(wt, ws, rows[:, 2], window_s)
    pushes = Pushes(force_N=jnp.asarray(rows[:, :1], v_ref.dtype),
                    dir_deg=jnp.asarray(rows[:, 1:2], v_ref.dtype),
                    t_onset_s=jnp.asarray(rows[:, 2:3], v_ref.dtype))
    return rows, s, seconds, pushes, v_ref


def build(method: str, rule_kw: dict, ctl_kw: dict, wbc_kw: dict | None = None):
    """(sim, policy or None) for ``method`` with the controller overrides ``ctl_kw`` and the
    WBC overrides ``wbc_kw``."""
    from kangaroo_mjx.controller import ControllerConfig, default_wbc_config
    from kangaroo_mjx.policy import Policy, make_policy_sim
    from kangaroo_mjx.region_rule import CaptureRegionRule
    from kangaroo_mjx.robot import RobotInfo, load_model

    m = load_model()
    wbc_cfg = default_wbc_config(RobotInfo.from_model(m), **wbc_kw) if wbc_kw else None
    if method == "baseline":
        return make_policy_sim(ControllerConfig(**ctl_kw), "baseline", m, wbc_cfg=wbc_cfg,
                               max_pushes=1), None
    if method == "rule":
        pol = CaptureRegionRule.with_overrides(rule_kw, ctl_kw)
    else:
        if ctl_kw or wbc_kw:
            raise ValueError("--controller and --wbc apply to baseline and rule only (a policy "
                             "acts through the controller it was trained with)")
        pol = Policy.load(method)
    return make_policy_sim(pol.controller_cfg, pol.sim_mode, m, wbc_cfg=wbc_cfg,
                           max_pushes=1), pol


def first_contact(m, sensor, lg_i, row, sole_ids):
    """The record of robot ``lg_i``'s first leg contact (module docstring), or None."""
    sc = np.asarray(lg_i.self_collision)
    if not sc[-1]:
        return None
    j0 = int(np.argmax(sc))
    d = mujoco.MjData(m)
    name = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)  # noqa: E731
    pairs, j = [], j0
    for j in range(max(j0 - 1, 0), min(j0 + 3, sc.size)):
        d.qpos[:] = lg_i.qpos[j]
        mujoco.mj_forward(m, d)
        pairs = sorted({tuple(sorted((name(c.geom1), name(c.geom2))))
                        for c in d.contact[:d.ncon]
                        if c.dist <= SEARCH_TOL_M and sensor._is_self(int(c.geom1),
                                                                        int(c.geom2))})
        if pairs:
            break
    w, x, y, z = lg_i.qpos[j, 3:7]
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    R = np.asarray(rot2d(-yaw))  # world -> heading frame
    left = bool(lg_i.swing_left[j])
    sg = 1.0 if left else -1.0
    stance, swing = (sole_ids[1], sole_ids[0]) if left else (sole_ids[0], sole_ids[1])
    p_st = d.site_xpos[stance, :2]
    sw = R @ (d.site_xpos[swing, :2] - p_st)
    fs = R @ (np.asarray(lg_i.footstep_W[j]) - p_st)
    return dict(dt_s=round(float(lg_i.t_s[j] - row[2]), 3), in_ss=bool(lg_i.in_ss[j]),
                geoms=[list(p) for p in pairs],
                swing_sole_m=[round(float(sw[0]), 3), round(float(sg * sw[1]), 3),
                              round(float(d.site_xpos[swing, 2]), 3)],
                footstep_m=[round(float(fs[0]), 3), round(float(sg * fs[1]), 3)],
                theta_deg=round(math.degrees(float(lg_i.theta_rad[j])), 1),
                wbc_failed=int((~np.asarray(lg_i.wbc_ok[max(j0 - WBC_WINDOW + 1, 0):j0 + 1],
                                            bool)).sum()))


def main(argv=None) -> int:
    from kangaroo_mjx.controller import ControllerConfig
    from kangaroo_mjx.envs.runners import ChunkRunner
    from kangaroo_mjx.policy import PolicyDriver
    from kangaroo_mjx.region_rule import RegionRuleConfig

    ap = argparse.ArgumentParser(prog="python -m experiments.leg_contacts",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--method", default="rule",
                    help="baseline, rule, or a policy folder (default rule)")
    add_push_args(ap)
    ap.add_argument("--wbc", nargs="*", default=[], metavar="KEY=VALUE",
                    help="wbc_jax.WBCConfig fields over the model's defaults")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/leg_contacts.json"))
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    check_push_args(ap, a)
    if a.method not in ("baseline", "rule") and not pathlib.Path(a.method).is_dir():
        ap.error(f"--method must be baseline, rule or a policy folder, got {a.method!r}")
    try:
        from kangaroo_mjx.wbc_jax import WBCConfig
        rule_kw = key_values(a.rule, "--rule", RegionRuleConfig)
        ctl_kw = key_values(a.controller, "--controller", ControllerConfig)
        wbc_kw = key_values(a.wbc, "--wbc", WBCConfig)
        sim, pol = build(a.method, rule_kw, ctl_kw, wbc_kw)
    except (ValueError, FileNotFoundError) as e:
        ap.error(str(e))
    setup_logging(a.quiet)
    driver = PolicyDriver(sim, pol) if pol is not None else None
    t0 = time.perf_counter()
    rows, s, seconds, pushes, v_ref = pushed_start(sim, driver, a, sim.cfg.recovery_window_s)
    B = len(rows)
    runner = ChunkRunner(sim, chunk_s=0.5, batched=True, driver=driver)
    _, lg, _ = runner.run(s, seconds, jnp.tile(v_ref, (B, 1)), pushes, None,
                          label="leg_contacts")
    lg = jax.tree.map(np.asarray, lg)
    sole_ids = [mujoco.mj_name2id(sim.m, mujoco.mjtObj.mjOBJ_SITE, n)
                for n in ("leg_left_sole", "leg_right_sole")]
    trials, pairs = [], collections.Counter()
    for i in range(B):
        one = jax.tree.map(lambda x, i=i: x[i], lg)
        fell = bool(one.fell[-1])
        after = np.asarray(one.t_s) >= rows[i, 2]
        if fell:
            after &= np.arange(after.size) <= int(np.argmax(one.fell))
        wbc_fail = float((~np.asarray(one.wbc_ok, bool))[after].mean()) if after.any() else 0.0
        rec = dict(force_N=float(rows[i, 0]), direction_deg=float(rows[i, 1]),
                   onset_s=float(rows[i, 2]), fell=fell,
                   fall_dt_s=(round(float(one.t_s[int(np.argmax(one.fell))] - rows[i, 2]), 3)
                              if fell else None),
                   wbc_failed_frac=round(wbc_fail, 3), leg_contact=bool(one.self_collision[-1]))
        c = first_contact(sim.m, sim.sensor, one, rows[i], sole_ids)
        if c is not None:
            rec["contact"] = c
            pairs.update("+".join(p) for p in c["geoms"])
        trials.append(rec)
    summary = dict(n=B, fell=sum(t["fell"] for t in trials),
                   leg_contact=sum(t["leg_contact"] for t in trials),
                   neither=sum(not t["fell"] and not t["leg_contact"] for t in trials),
                   contact_then_fell=sum(t["fell"] and "contact" in t
                                         and t["contact"]["dt_s"] <= t["fall_dt_s"]
                                         for t in trials),
                   contact_after_wbc_fail=sum("contact" in t and t["contact"]["wbc_failed"] > 0
                                              for t in trials),
                   wbc_failed_frac_mean={
                       g: (round(float(np.mean(v)), 3) if v else None) for g, v in (
                           ("touched", [t["wbc_failed_frac"] for t in trials
                                        if t["leg_contact"]]),
                           ("fell_untouched", [t["wbc_failed_frac"] for t in trials
                                               if t["fell"] and not t["leg_contact"]]),
                           ("neither", [t["wbc_failed_frac"] for t in trials
                                        if not t["fell"] and not t["leg_contact"]]))},
                   first_contact_geoms=dict(pairs.most_common()))
    out = run_info(method=a.method, rule=rule_kw, controller=ctl_kw, wbc=wbc_kw, vref_mps=a.vref,
                   wall_s=round(time.perf_counter() - t0, 1), summary=summary, trials=trials)
    write_json_atomic(a.out, out)
    log.info("summary: %s", summary)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
