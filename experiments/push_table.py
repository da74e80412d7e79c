"""Baseline push recovery table (MJX, batched): the largest force recovered per direction and
phase quarter, and a plot of the step-timing adaptation for one push.

Protocol:
  - every robot walks at 0.3 m/s under the baseline controller (model-based timing, theta = 0);
  - all robots run the same unpushed pre-roll to ``--t-pre`` seconds; a reference robot then
    walks on, and its phase log gives the first double support (DS) and the following single
    support (SS) that start at least 0.1 s after ``--t-pre``;
  - each pushed robot gets one 0.1 s push on the torso with its onset in the middle of one
    phase quarter: first / second half of that DS, first / second half of that SS;
  - directions every 360 / ``--n-dirs`` degrees in the heading frame (0 forward, 90 left), forces
    ``--forces`` (default 50 to 800 N in steps of 50 N);
  - recovered = no fall within 3 s of the onset and the step part of the DCM error settled
    (``envs.walking_sim.SimConfig``: below 5 mm for 0.5 s) within that window.
The table reports, per quarter and direction, the largest force F such that every force up to F
was recovered (``max_recovered_N``; marked ">=" where no tested force failed), and the largest
recovered force at all. ``--search grid`` (default) runs every (condition, force) robot in one
batch, which suits a GPU; ``--search ladder`` runs one batch per force level, every condition at
that force, and stops once every condition has failed at least once. The ladder gives the same
``max_recovered_N`` at a fraction of the CPU time, but ``max_any_recovered_N`` only over the
forces it tried. Outputs go to
``--out``: ``push_table.json``, ``push_table.md``, ``push_polar.png`` and ``push_trem.png``.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import int_list, robot_log, run_info, setup_logging, tile
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.runners import ChunkRunner
from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim
from kangaroo_mjx.evaluation.metrics import PHASE_QUARTERS, phase_quarter_onsets, summarize
from kangaroo_mjx.results_io import write_json_atomic


def force_levels(text: str) -> list[float]:
    """argparse type: ``LO:HI:STEP`` or a comma list of forces in (0, 5000] N."""
    try:
        if ":" in text:
            lo, hi, st = (float(x) for x in text.split(":"))
            if st <= 0:
                raise ValueError
            forces = [float(x) for x in np.arange(lo, hi + 1e-9, st)]
        else:
            forces = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--forces must be LO:HI:STEP (STEP > 0) or a comma list of numbers, got {text!r}"
        ) from None
    if not forces or min(forces) <= 0 or max(forces) > 5000:
        raise argparse.ArgumentTypeError(f"--forces must lie in (0, 5000] N, got {text!r}")
    return forces


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--forces", type=force_levels, default=force_levels("50:800:50"),
                    help="LO:HI:STEP or a comma list [N]")
    ap.add_argument("--n-dirs", type=int, default=8)
    ap.add_argument("--quarters", type=int_list("--quarters", 0, 3), default=[0, 1, 2, 3],
                    help="which quarters (0-3)")
    ap.add_argument("--t-pre", type=float, default=2.5, help="unpushed pre-roll [s]")
    ap.add_argument("--vref", type=float, default=0.3)
    ap.add_argument("--chunk-s", type=float, default=0.5)
    ap.add_argument("--search", choices=("grid", "ladder"), default="grid",
                    help="grid: all forces in one batch (GPU); ladder: one force per batch, "
                         "stopping once every condition has failed (CPU)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/push_table"))
    a = ap.parse_args(argv)
    setup_logging()
    forces, quarters = a.forces, a.quarters
    if not 1 <= a.n_dirs <= 72:
        ap.error(f"--n-dirs must be in [1, 72], got {a.n_dirs}")
    dirs = [360.0 * k / a.n_dirs for k in range(a.n_dirs)]
    cfg = SimConfig(log_every=10)
    sim = WalkingSim(cfg=cfg)
    conds = [(q, d) for q in quarters for d in dirs]
    # grid: every (condition, force) robot in one batch; ladder: one batch per force level,
    # all conditions at that force, until every condition has failed once (same compiled step)
    levels = [forces] if a.search == "grid" else [[f] for f in forces]
    B = len(conds) * len(levels[0]) + 1  # + the unpushed reference robot (index 0)
    print(f"{a.search} search: {len(conds)} conditions x {len(forces)} forces, batches of "
          f"{B - 1} pushed robots + 1 reference on {jax.devices()[0].device_kind}", flush=True)
    q0, v0 = sim.keyframe_state()
    s = sim.reset(np.tile(q0, (B, 1)), np.tile(v0, (B, 1)))
    v = tile(jnp.asarray([a.vref, 0.0], jnp.float32), B)
    none = tile(Pushes.make([]), B)
    runner = ChunkRunner(sim, chunk_s=a.chunk_s, batched=True)
    t0 = time.perf_counter()
    s_pre, log_pre, tm = runner.run(s, a.t_pre, v, none, label="pre-roll")
    _, log_ref, _ = runner.run(s_pre, 1.5, v, none, label="phase timing")
    ref0 = robot_log(log_ref, 0)
    onsets, timing = phase_quarter_onsets(ref0, a.t_pre + 0.1)
    print(f"phase timing after the pre-roll: {timing}; onsets {np.round(onsets, 3)}",
          flush=True)
    t_run = max(onsets[q] for q in quarters) + cfg.recovery_window_s - a.t_pre + 0.05
    res, where, level_logs, failed, ref_fell = [], [], [], set(), False
    for lv, fl in enumerate(levels):
        cases = [(q, d, f) for (q, d) in conds for f in fl]
        plist = [[]] + [[(f, d, onsets[q])] for (q, d, f) in cases]
        pushes = jax.tree.map(lambda *x: jnp.stack(x), *[Pushes.make(p) for p in plist])
        s_end, log, _ = runner.run(s_pre, t_run, v, pushes,
                                   label=f"pushed {'/'.join(f'{f:g}' for f in fl)} N")
        ref_fell |= bool(np.asarray(s_end.fell)[0])
        full = jax.tree.map(lambda x, y: np.concatenate([x, y], axis=1), log_pre, log)
        level_logs.append(full)
        for i, (q, d, f) in enumerate(cases, start=1):
            one = robot_log(full, i)
            sm = summarize(one, plist[i], cfg, v_ref_W=(a.vref, 0.0))
            p = sm["pushes"][0]
            res.append(dict(quarter=q, dir_deg=d, force_N=f, recovered=p["recovered"],
                            recovery_time_s=p["recovery_time_s"], fell=sm["fell"],
                            self_collision=sm["self_collision"]))
            where.append((lv, i))  # res[k] is robot i of level lv
            if not p["recovered"]:
                failed.add((q, d))
        if a.search == "ladder":
            n_rec = sum(r["recovered"] for r in res[-len(cases):])
            print(f"  {fl[0]:g} N: {n_rec}/{len(cases)} recovered; {len(failed)}/{len(conds)} "
                  f"conditions have failed once", flush=True)
            if len(failed) == len(conds):
                break
    wall = time.perf_counter() - t0
    table = {}
    for q in quarters:
        for d in dirs:
            rs = sorted((r for r in res if r["quarter"] == q and r["dir_deg"] == d),
                        key=lambda r: r["force_N"])
            mono = 0.0
            for r in rs:
                if not r["recovered"]:
                    break
                mono = r["force_N"]
            anyrec = max([r["force_N"] for r in rs if r["recovered"]], default=0.0)
            table[f"{q}/{d:g}"] = dict(max_recovered_N=mono, max_any_recovered_N=anyrec,
                                       never_failed=all(r["recovered"] for r in rs))
    out = run_info(vref_mps=a.vref, forces_N=forces, dirs_deg=dirs,
                   quarters=[PHASE_QUARTERS[q] for q in quarters], onsets_s=onsets,
                   phase_timing=timing, search=a.search, reference_fell=ref_fell,
                   first_chunk_s=tm["first_chunk_s"], wall_s=wall, table=table, cases=res)
    write_json_atomic(a.out / "push_table.json", out)
    lines = ["| quarter | " + " | ".join(f"{d:g} deg" for d in dirs) + " |",
             "| --- |" + " --- |" * len(dirs)]
    for q in quarters:
        lines.append(f"| {PHASE_QUARTERS[q]} | " + " | ".join(
            _cell(table[f"{q}/{d:g}"]) for d in dirs) + " |")
    (a.out / "push_table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"wall {wall:.1f} s (first chunk with compile {tm['first_chunk_s']:.1f} s)")
    _figures(a.out, level_logs, where, res, quarters, dirs, table, onsets)
    return 0


def _cell(entry):
    """Markdown cell: the largest force recovered, '>=' where no tested force failed."""
    return (">=" if entry["never_failed"] else "") + f"{entry['max_recovered_N']:g}"


def _figures(out_dir, level_logs, where, res, quarters, dirs, table, onsets):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # polar plot of the largest recovered force per direction, one curve per quarter
    fig = plt.figure(figsize=(5.5, 5))
    ax = fig.add_subplot(projection="polar")
    th = np.deg2rad(dirs + [dirs[0]])
    for q in quarters:
        r = [table[f"{q}/{d:g}"]["max_recovered_N"] for d in dirs]
        ax.plot(th, r + [r[0]], "o-", label=PHASE_QUARTERS[q])
    ax.set_title("baseline: largest force recovered [N]\n(0 deg = forward, 90 deg = left)")
    ax.legend(loc="lower left", fontsize=7, bbox_to_anchor=(-0.15, -0.15))
    fig.tight_layout()
    fig.savefig(out_dir / "push_polar.png", dpi=120)
    plt.close(fig)

    # T_rem adaptation: of the recovered pushes (in SS first half if there are any), the one
    # whose adapted T_rem fell furthest below the nominal one within 1.5 s of the onset
    rec = [i for i, r in enumerate(res) if r["recovered"]]
    pref = [i for i in rec if res[i]["quarter"] == 2] or rec
    if not pref:
        return

    def robot(k):
        lv, i = where[k]
        return robot_log(level_logs[lv], i)

    def shortening(k):
        one = robot(k)
        t_k = np.asarray(one.t_s)
        t0_k = onsets[res[k]["quarter"]]
        w = (t_k > t0_k) & (t_k < t0_k + 1.5)
        d = np.asarray(one.T_rem_nom_s)[w] - np.asarray(one.T_rem_s)[w]
        return float(np.max(d, initial=0.0))

    k = max(pref, key=shortening)
    one = robot(k)
    ref = robot_log(level_logs[where[k][0]], 0)
    c = res[k]
    t0 = onsets[c["quarter"]]
    t = np.asarray(one.t_s)
    sel = (t > t0 - 0.4) & (t < t0 + 2.0)
    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axs[0].plot(t[sel], one.T_rem_nom_s[sel], "--", color="gray", label="T_rem nominal")
    axs[0].plot(t[sel], one.T_rem_s[sel], color="C3", label="T_rem adapted (QP)")
    axs[0].set_ylabel("T_rem [s]")
    axs[0].legend(fontsize=8)
    axs[1].plot(t[sel], ref.footstep_W[sel, 1], ":", color="k", label="unpushed robot")
    axs[1].plot(t[sel], one.footstep_nom_W[sel, 1], "--", color="gray", label="nominal")
    axs[1].plot(t[sel], one.footstep_W[sel, 1], color="C0", label="adapted")
    axs[1].set_ylabel("next footstep y [m]")
    axs[1].legend(fontsize=8)
    axs[2].plot(t[sel], np.linalg.norm(one.xi_step_W[sel], axis=-1), color="C2")
    axs[2].set_ylabel("|xi_step| [m]")
    axs[2].set_xlabel("t [s]")
    for ax in axs:
        ax.axvspan(t0, t0 + 0.1, color="orange", alpha=0.3)
    axs[0].set_title(f"baseline, {c['force_N']:g} N toward {c['dir_deg']:g} deg in "
                     f"{PHASE_QUARTERS[c['quarter']]} (orange: push)")
    fig.tight_layout()
    fig.savefig(out_dir / "push_trem.png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
