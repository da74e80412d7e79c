"""Which leg geoms meet first, in the headroom's best schedules that touch the legs (lab).

Usage::

    PYTHONPATH=. python lab/contact_pairs.py \
        --headroom docs/results/headroom/capacity_push_torso_com.json [--all] [--batch 64] \
        [--set SECTION.KEY=VALUE ...] [--out lab/contact_pairs_torso_com.json]

For each trial of a headroom record whose best schedule touched the legs (``--all``: every
trial), the best schedule is run again in MJX from the same branched walk as the headroom tool
(``evaluation.trials.record_walk`` and ``branch_from``, ``controller.StepSchedule`` held for the
record's ``hold_s``, the record's setup, ``parametrised_qp``), and every 1 ms tick each
left-right pair of leg geoms that has contact slots is checked: the first tick at which a
pair's slots report ``dist <= 0`` before any fall is kept. In this model those are the 9 pairs
of the thigh, shank and ankle capsules (a sole box has no slot against the other leg), the
pairs the WBC's leg-clearance rows (``wbc_jax``) hold.

Reported per trial: the first pair to touch and when (after the onset), every pair that
touched, fell, and whether the run agrees with the record's outcome (fell, touched). The
summary counts the first pairs.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from kangaroo_mjx import config as config_lib
from kangaroo_mjx.controller import StepSchedule
from kangaroo_mjx.evaluation import trials as T


def pair_masks(sim):
    """(names [P], masks [P, ncon] bool): each left-right pair of leg geoms and its contact
    slots, as ``ContactSensor`` resolves them."""
    from kangaroo_mjx.robot import mjx

    sen = sim.sensor
    con = jax.jit(mjx.forward)(sim.mx, mjx.make_data(sim.mx))._impl.contact
    g1, g2 = np.asarray(con.geom[:, 0]), np.asarray(con.geom[:, 1])
    left, right = (sorted(sen.leg[k]) for k in range(2))
    names, masks = [], []
    for a in left:
        for b in right:
            m = sen._pair_mask(g1, g2, a, b)
            if m.any():
                names.append(f"{mujoco.mj_id2name(sim.m, mujoco.mjtObj.mjOBJ_GEOM, a)}|"
                             f"{mujoco.mj_id2name(sim.m, mujoco.mjtObj.mjOBJ_GEOM, b)}")
                masks.append(m)
    return names, np.stack(masks)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--headroom", type=pathlib.Path, required=True)
    ap.add_argument("--all", action="store_true", help="every trial, not only touched ones")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--out", type=pathlib.Path, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="an override of the record's setup (config's syntax)")
    a = ap.parse_args(argv)
    rec = json.loads(a.headroom.read_text())
    setup = config_lib.apply_overrides(config_lib.Setup.from_dict(rec["setup"]), a.set)
    hold_s = float(rec["key"]["hold_s"])
    chosen = [t for t in rec["trials"] if a.all or t["best"]["self_collision"]]
    if not chosen:
        ap.error("no trial to run")
    rows = np.array([[t["force_N"], t["direction_deg"], t["onset_s"]] for t in chosen])
    sch = np.array([[t["best"]["f_hz"], t["best"]["r"], np.radians(t["best"]["theta_deg"])]
                    for t in chosen])
    sim = setup.sim(mode="parametrised_qp", max_pushes=1)
    names, masks = pair_masks(sim)
    masks_j = jnp.asarray(masks)
    dtype = jnp.result_type(float)
    v_ref = jnp.asarray([0.3, 0.0], dtype)
    window = sim.cfg.recovery_window_s
    nominal = StepSchedule(f_hz=jnp.asarray(sch[0, 0], dtype), r_ss=jnp.asarray(sch[0, 1], dtype),
                           theta_rad=jnp.asarray(0.0, dtype), t_start_s=jnp.asarray(-1.0, dtype),
                           t_end_s=jnp.asarray(-1.0, dtype))
    t0 = time.perf_counter()
    walk_t, walk_s, _ = T.record_walk(sim, None, v_ref, float(rows[:, 2].max()) + 1e-6,
                                      t_from_s=max(float(rows[:, 2].min()) - T.BRANCH_EVERY_S,
                                                   0.0), params=nominal)
    n_ticks = 50

    def chunk(st, push, prm, first):
        def tick(carry, _):
            s, f = carry
            s = sim.step(s, v_ref, push, prm)[0]
            hit = jnp.any((s.data._impl.contact.dist <= 0.0)[None, :] & masks_j, axis=1)
            f = jnp.where(hit & ~s.fell & ~jnp.isfinite(f), s.ctl.t_s, f)
            return (s, f), None

        return jax.lax.scan(tick, (st, first), None, length=n_ticks)[0]

    chunk = jax.jit(jax.vmap(chunk))
    out = []
    for lo in range(0, len(rows), a.batch):
        idx = np.arange(lo, min(lo + a.batch, len(rows)))
        pad = np.concatenate([idx, np.repeat(idx[-1:], a.batch - len(idx))])
        sub = rows[pad]
        s, seconds = T.branch_from(walk_t, walk_s, sub[:, 2], window)
        push = T._row_pushes(sub, dtype)
        prm = StepSchedule(f_hz=jnp.asarray(sch[pad, 0], dtype),
                           r_ss=jnp.asarray(sch[pad, 1], dtype),
                           theta_rad=jnp.asarray(sch[pad, 2], dtype),
                           t_start_s=jnp.asarray(sub[:, 2], dtype),
                           t_end_s=jnp.asarray(sub[:, 2] + hold_s, dtype))
        first = jnp.full((len(pad), len(names)), jnp.inf, dtype)
        t_end = sub[:, 2] + window
        n_chunks = int(np.ceil(seconds / (n_ticks * sim.dt_s)))
        for k in range(n_chunks):
            s, first = chunk(s, push, prm, first)
            done = np.asarray(s.fell) | (np.asarray(s.ctl.t_s) >= t_end - 1e-6)
            if k % 10 == 0:
                print(f"[contact pairs] batch from {lo}: chunk {k + 1}/{n_chunks}, "
                      f"fallen {int(np.asarray(s.fell).sum())}, wall "
                      f"{time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            if done.all():
                break
        first = np.asarray(first)
        fell = np.asarray(s.fell)
        fall_t = np.asarray(s.fall_time_s)
        for j, i in enumerate(idx):
            t = chosen[i]
            ft = first[j] - rows[i, 2]
            touched = np.isfinite(ft) & (first[j] <= rows[i, 2] + window)
            order = [names[p] for p in np.argsort(ft) if touched[p]]
            out.append(dict(force_N=t["force_N"], direction_deg=t["direction_deg"],
                            onset_s=t["onset_s"], quarter=t["quarter"], side=t["side"],
                            schedule=[t["best"]["theta_deg"], t["best"]["f_hz"], t["best"]["r"]],
                            first_pair=order[0] if order else None,
                            first_touch_after_onset_s=float(np.min(ft)) if order else None,
                            pairs=order, fell=bool(fell[j]),
                            fall_after_onset_s=(float(fall_t[j] - rows[i, 2])
                                                if fell[j] else None),
                            record_fell=t["best"]["fell"],
                            record_self_collision=t["best"]["self_collision"]))
    counts = {}
    for r in out:
        counts[r["first_pair"]] = counts.get(r["first_pair"], 0) + 1
    summary = dict(n=len(out), first_pair_counts=counts, pairs=names,
                   touched=sum(1 for r in out if r["pairs"]),
                   agree_fell=sum(r["fell"] == r["record_fell"] for r in out),
                   agree_touched=sum(bool(r["pairs"]) == r["record_self_collision"] for r in out),
                   wall_s=time.perf_counter() - t0, device=str(jax.devices()[0]),
                   headroom=str(a.headroom), overrides=a.set)
    text = json.dumps(dict(summary=summary, trials=out), indent=1)
    if a.out:
        a.out.write_text(text + "\n")
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
