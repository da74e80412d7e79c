"""Maximal-recoverable-disturbance contours, baseline against RL (``make eval-contours``).

Usage::

    python -m experiments.eval_contours [--preset {cpu,gpu}] [--trials-per-quarter N]
        [--methods baseline,rl] [--policy DIR|rule] [--n-boot B] [--engine-check K]
        [--engine-check-only] [--batch N] [--worker I/N] [--seed 0] [--out results/contours]
        [--setup PRESET] [--set SECTION.KEY=VALUE ...]

The paper's protocol (section "Experiments"): walking at 0.3 m/s, one push of 0.1 s per
robot at a uniformly random time within a phase quarter (DS1, DS2, SS1, SS2: the halves of a
double support and of the single support after it), in a uniformly random direction. The
force is drawn from U(0, 800) N (the paper samples 200-800 N; the baseline fails below 200 N
in some directions, so the range starts at 0 and 200 N is marked on the figures). The quarter
windows come from each method's own walk from rest (the first double support after 3 s and the
single support after it: the policy's timing differs from the baseline's); both methods get
the same forces, directions and relative onsets within the windows. Success is the paper's: no fall
within 3 s of the push; ``recovered`` (settled) is reported beside it. The trials branch from
one recorded unpushed walk per method (``evaluate.run_trials(..., start="branch")``: each
starts from the walk's last state, every 20 ms, before its onset), and a batch stops once
every robot has fallen or passed its 3 s; the plain-MuJoCo check walks from rest.

Per quarter and method, ``evaluation.contours`` fits an RBF SVM (C and gamma by
cross-validation, reported), takes the largest recovered force every 5 deg, a bootstrap band
(refit per resample) and the contour's area, and the RL / baseline area ratio with its
interval. Writes ``OUT/contours.json``, ``OUT/report.md`` (tables every 15 deg, the settings,
the policy, commit, device, date, wall time), ``OUT/contours_polar.png`` (the four-panel
comparison with bands), ``OUT/contours_scatter.png`` (trials and boundaries), and the trial
records per method (``OUT/records_<method>.json``), which a re-run with the same settings
reuses instead of simulating again. The records name the policy by its content
(``Policy.fingerprint``) and keep the quarter windows of the walk that made them, so records
made on one machine (a GPU) are reused on another (a CPU), where ``--engine-check K`` re-runs K
random trials of them per method with plain MuJoCo and reports how many end the same way.
While a method runs, each finished batch is added to ``OUT/records_<method>.partial.json``; a
re-run with the same settings takes it up and simulates only the batches not in it (the
batches are cut the same way every time, so the records equal an uninterrupted run's). The
engine check keeps its MuJoCo records per method the same way (``OUT/engine_<method>.json``,
``.partial.json`` while it runs), and ``--engine-check-only`` runs just that check, so it can
run in a process of its own beside the MJX trials of the same ``OUT``; a later run reuses its
records, and ``OUT/engine_check.json`` holds the comparison. ``--worker I/N`` shares the MJX
batches among N processes (on a CPU of many cores, say): worker I simulates the batches b with
b % N == I into ``records_<method>.partial.wIofN.json``, and a run without ``--worker`` takes
up every partial file and assembles the records, the report and the engine check.

Both methods run on the same controller settings: the policy's (``Policy.setup``), or the
code's defaults where no policy is loaded (``--methods baseline`` without ``--policy``);
``--setup`` and ``--set`` replace them (the policy then acts through the settings given,
``Policy.with_setup``). ``--policy rule`` makes the "rl" method the capture-region rule
(``region_rule.CaptureRegionRule``) on the controller of ``--setup`` (``default``: ``learn``,
``evaluate.RULE_DEFAULT_SETUP``) and ``--set``. The
baseline's records name those settings by their content, so records of another controller are
not reused.

Presets: ``cpu`` 16 trials per quarter and method in MJX batches of 64 (a pipeline check on 2
cores, about 10 minutes per method), ``gpu`` the paper's 1000 in one batch of 4000 per method.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import logging
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import matplotlib
import numpy as np
from scipy.stats import binomtest

from experiments.common import choice_list, run_info, setup_logging
from kangaroo_mjx import config as config_lib
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.runners import ChunkRunner
from kangaroo_mjx.evaluate import load_policy
from kangaroo_mjx.evaluation import contours as C
from kangaroo_mjx.evaluation.metrics import phase_quarter_onsets
from kangaroo_mjx.evaluation.trials import run_trials
from kangaroo_mjx.policy import DEFAULT_POLICY, Policy, PolicyDriver
from kangaroo_mjx.results_io import json_text, write_json_atomic

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

log = logging.getLogger("kangaroo_mjx.experiments.eval_contours")
QUARTERS = ("DS1", "DS2", "SS1", "SS2")
PRESETS = dict(cpu=dict(trials_per_quarter=16, n_boot=50, engine_check=4, batch=64),
               gpu=dict(trials_per_quarter=1000, n_boot=200, engine_check=200, batch=4000))
DIRECTIONS = np.arange(0.0, 360.0, 5.0)


def setup_fingerprint(setup) -> str:
    """16 hex digits of the SHA-256 of a ``config.Setup``'s settings."""
    text = json.dumps(setup.to_dict(), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def quarter_windows(vref_mps: float, policy=None, t_after_s: float = 3.0,
                    setup=None) -> dict:
    """{quarter: (start_s, end_s)} of a walk from rest (the baseline's on ``setup``, default
    the code's, or ``policy``'s): the halves of the first double support that starts at or
    after ``t_after_s`` and of the single support after it."""
    setup = setup if setup is not None else config_lib.resolve()
    sim = (setup.sim(mode="baseline", max_pushes=1) if policy is None
           else policy.make_sim(max_pushes=1))
    driver = None if policy is None else PolicyDriver(sim, policy)
    s0 = sim.reset() if driver is None else driver.init(sim.reset())
    _, lg, _ = ChunkRunner(sim, chunk_s=0.5, driver=driver).run(
        s0, t_after_s + 1.5, jnp.asarray([vref_mps, 0.0]), Pushes.make([], 1),
        label="phase timing")
    _, tm = phase_quarter_onsets(lg, t_after_s)
    ds, ss = tm["ds_start_s"], tm["ss_start_s"]
    T_ds, T_ss = tm["T_ds_s"], tm["T_ss_s"]
    return dict(DS1=(ds, ds + T_ds / 2), DS2=(ds + T_ds / 2, ss), SS1=(ss, ss + T_ss / 2),
                SS2=(ss + T_ss / 2, ss + T_ss))


def make_rows(windows: dict, n: int, seed: int, f_max_N: float = 800.0):
    """{quarter: [n, 3] rows (force_N, direction_deg, onset_s)}, reproducible from ``seed``;
    the onset at a uniform fraction of the quarter's window (the same fractions, forces and
    directions for any windows of the same seed)."""
    rng = np.random.default_rng(seed)
    out = {}
    for q in QUARTERS:
        f, d, u = rng.uniform(0.0, f_max_N, n), rng.uniform(0.0, 360.0, n), rng.uniform(0, 1, n)
        lo, hi = windows[q]
        out[q] = np.stack([f, d, lo + u * (hi - lo)], axis=1)
    return out


def analyse(records: dict, *, n_boot: int, seed: int) -> dict:
    """Per quarter and method: SVM, contour, band and area; per quarter the area ratio."""
    out = {}
    for q in QUARTERS:
        out[q] = {}
        for method, recs in records.items():
            rs = [r for r in recs if r["planned_quarter"] == q]
            f = np.array([r["force_N"] for r in rs])
            d = np.array([r["direction_deg"] for r in rs])
            ok = np.array([not r["fell"] for r in rs])
            model, info = C.fit_svm(f, d, ok, folds=3, seed=seed)
            radius = C.max_force(model, DIRECTIONS)
            band = C.bootstrap(f, d, ok, DIRECTIONS, C=info["C"], gamma=info["gamma"],
                               n_boot=n_boot, seed=seed)
            out[q][method] = dict(
                n_trials=len(rs), success=int(ok.sum()),
                recovered=int(sum(r["recovered"] for r in rs)),
                onset_quarter_agrees=int(sum(r["quarter"] == q for r in rs)),
                svm=info, directions_deg=DIRECTIONS.tolist(), max_force_N=radius.tolist(),
                band_lo_N=band["lo_N"].tolist(), band_hi_N=band["hi_N"].tolist(),
                area=C.contour_area(DIRECTIONS, radius), area_band=[band["area_lo"],
                                                                    band["area_hi"]],
                _areas=band["areas"])
        if {"baseline", "rl"} <= set(out[q]):
            med, lo, hi, n_ok = C.area_ratio(out[q]["rl"]["_areas"],
                                             out[q]["baseline"]["_areas"])
            out[q]["area_ratio_rl_over_baseline"] = dict(median=med, lo=lo, hi=hi,
                                                         resamples=n_ok)
            out[q]["paired"] = paired_outcomes(
                [r for r in records["baseline"] if r["planned_quarter"] == q],
                [r for r in records["rl"] if r["planned_quarter"] == q])
            out[q]["enclosure"] = enclosure(out[q]["baseline"], out[q]["rl"])
    for q in QUARTERS:
        for m in records:
            out[q][m].pop("_areas")
    return out


def first_other_push(a: list, b: list) -> int | None:
    """The index of the first of two equally long record lists' trials whose push (force,
    direction, planned quarter) differs, or None where they are the same pushes in order."""
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        if (abs(x["force_N"] - y["force_N"]) > 1e-6
                or abs(x["direction_deg"] - y["direction_deg"]) > 1e-6
                or x.get("planned_quarter") != y.get("planned_quarter")):
            return i
    return None


def paired_outcomes(base: list, rl: list) -> dict:
    """The two methods' outcomes (no fall within 3 s) trial by trial, on the same pushes.

    Both methods' rows share forces, directions and relative onsets (``make_rows``), so trial
    i of one is trial i of the other. Returns the counts of trials both survive, only one
    survives, or neither, and the exact two-sided McNemar p-value (a binomial test of the
    discordant pairs against 1/2; 1.0 where there are none).

    Raises:
      ValueError: if the records are not the same pushes (force, direction) in the same order.
    """

    if len(base) != len(rl) or first_other_push(base, rl) is not None:
        raise ValueError("paired_outcomes: the baseline and rl records are not the same pushes "
                         "in the same order")
    ok_b = np.array([not r["fell"] for r in base])
    ok_r = np.array([not r["fell"] for r in rl])
    only_b, only_r = int(np.sum(ok_b & ~ok_r)), int(np.sum(ok_r & ~ok_b))
    p = binomtest(only_r, only_b + only_r, 0.5).pvalue if only_b + only_r else 1.0
    return dict(both=int(np.sum(ok_b & ok_r)), baseline_only=only_b, rl_only=only_r,
                neither=int(np.sum(~ok_b & ~ok_r)), p_mcnemar=float(p))


def enclosure(base: dict, rl: dict) -> dict:
    """Where the RL contour lies inside the baseline's, per direction of ``DIRECTIONS``.

    Returns ``encloses`` (RL's largest recovered force >= the baseline's in every direction),
    ``below_deg`` (the directions where it is smaller), ``largest_shortfall_N`` (0 where none)
    and ``below_beyond_band_deg`` (the directions where RL's upper band lies below the
    baseline's lower band: smaller beyond both bootstrap bands).
    """
    rb, rr = np.asarray(base["max_force_N"]), np.asarray(rl["max_force_N"])
    d = np.asarray(base["directions_deg"])
    below = rr < rb
    beyond = np.asarray(rl["band_hi_N"]) < np.asarray(base["band_lo_N"])
    return dict(encloses=bool(not below.any()), below_deg=d[below].tolist(),
                largest_shortfall_N=float(np.max(rb - rr, initial=0.0)),
                below_beyond_band_deg=d[beyond].tolist())


def _ranges(deg: list, step: float = 5.0) -> str:
    """'30 to 45, 120' for [30, 35, 40, 45, 120]: runs of consecutive directions ``step``
    apart, a run through 0 deg written from its negative start ('-10 to 5')."""
    if not deg:
        return "none"
    deg = sorted(deg)
    runs = [[deg[0], deg[0]]]
    for v in deg[1:]:
        if v - runs[-1][1] <= step + 1e-9:
            runs[-1][1] = v
        else:
            runs.append([v, v])
    if len(runs) > 1 and runs[0][0] == 0.0 and runs[-1][1] >= 360.0 - step - 1e-9:
        runs[0][0] = runs.pop()[0] - 360.0  # the run through 0 deg
    return ", ".join(f"{a:.0f}" if a == b else f"{a:.0f} to {b:.0f}" for a, b in runs)


def polar_figure(res: dict, series, path: pathlib.Path) -> None:
    """The four-panel polar figure of the contours with their bootstrap bands.

    Args:
      res: {quarter: {key: contour}}, each contour with ``directions_deg``, ``max_force_N``,
        ``band_lo_N`` and ``band_hi_N`` (``analyse``'s per-method fields).
      series: [(key, matplotlib colour, legend label)], the contours to draw (a key missing in
        a quarter is left out there).
      path: the PNG to write.
    """
    fig, axes = plt.subplots(1, 4, figsize=(16, 4.6), subplot_kw=dict(projection="polar"))
    # one radial scale for the four panels: the largest upper band edge, rounded up to 100 N
    # (at least 300 N, at most the protocol's 800 N), so that the contours fill the panels
    top = max((float(np.max(res[q][k]["band_hi_N"])) for q in QUARTERS for k, _, _ in series
               if k in res[q]), default=800.0)
    r_max = float(np.clip(np.ceil(1.1 * top / 100.0) * 100.0, 300.0, 800.0))
    for ax, q in zip(axes, QUARTERS, strict=True):
        for k, c, label in series:
            if k not in res[q]:
                continue
            r = res[q][k]
            th = np.deg2rad(np.r_[r["directions_deg"], r["directions_deg"][:1]])
            close = lambda v: np.r_[v, v[:1]]  # noqa: E731
            ax.fill_between(th, close(r["band_lo_N"]), close(r["band_hi_N"]), color=c, alpha=0.2)
            ax.plot(th, close(r["max_force_N"]), color=c, label=label)
        ax.plot(np.linspace(0, 2 * np.pi, 200), np.full(200, 200.0), "k:", lw=0.8,
                label="200 N")
        ax.set_title(q)
        ax.set_rmax(r_max)
        ax.set_rticks(np.arange(100.0, r_max + 1.0, 100.0))
        ax.set_rlabel_position(112.5)  # back left, where the contours are smallest
        ax.tick_params(axis="y", labelsize=7)
        for lab in ax.get_yticklabels():
            lab.set_bbox(dict(facecolor="white", edgecolor="none", alpha=0.7, pad=0.5))
        ax.set_theta_zero_location("N")  # forward up, left to the left
    axes[0].legend(fontsize=7, loc="lower left", bbox_to_anchor=(-0.25, -0.2))
    fig.suptitle("largest recovered push per direction (0 deg forward, 90 deg left), "
                 "with 95 % bootstrap bands")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figures(res: dict, records: dict, out_dir: pathlib.Path):
    colors = dict(baseline="C0", rl="C3")
    polar_figure(res, [(m, c, m) for m, c in colors.items()], out_dir / "contours_polar.png")
    methods = [m for m in colors if m in records]
    fig, axes = plt.subplots(len(methods), 4, figsize=(16, 4 * len(methods)), squeeze=False)
    for i, m in enumerate(methods):
        for j, q in enumerate(QUARTERS):
            ax = axes[i, j]
            rs = [r for r in records[m] if r["planned_quarter"] == q]
            for ok, mk, c in ((True, "o", "C2"), (False, "x", "C3")):
                sel = [r for r in rs if (not r["fell"]) == ok]
                d = np.deg2rad([r["direction_deg"] for r in sel])
                f = np.array([r["force_N"] for r in sel])
                ax.plot(f * np.cos(d), f * np.sin(d), mk, color=c, ms=4,
                        label="no fall" if ok else "fell")
            r = res[q][m]
            th = np.deg2rad(r["directions_deg"])
            rad = np.asarray(r["max_force_N"])
            ax.plot(np.r_[rad * np.cos(th), rad[:1]], np.r_[rad * np.sin(th), 0.0], "k-",
                    lw=1.2, label="SVM boundary")
            ax.set_aspect("equal")
            ax.set_xlim(-850, 850)
            ax.set_ylim(-850, 850)
            ax.set_title(f"{m}, {q}")
            ax.set_xlabel("F_x forward [N]")
            ax.set_ylabel("F_y left [N]")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "contours_scatter.png", dpi=90)
    plt.close(fig)


def report(res: dict, meta: dict, out_dir: pathlib.Path) -> str:
    win = {m: {q: [round(a, 3), round(b, 3)] for q, (a, b) in w.items()}
           for m, w in meta["windows"].items()}
    lines = [f"# Maximal recoverable pushes: {', '.join(meta['methods'])}", "",
             f"- command: `{meta['command']}`",
             f"- commit `{meta['commit']}`, device {meta['device']} ({meta['platform']}), "
             f"{meta['date']}, wall time {meta['wall_s']:.0f} s",
             f"- policy: {meta['policy']}"
             + (f" (fingerprint `{meta['policy_fingerprint']}`)"
                if meta.get("policy_fingerprint") else ""),
             f"- {meta['trials_per_quarter']} trials per quarter and method, forces U(0, 800) N, "
             f"directions U(0, 360) deg, onsets uniform in the quarter windows "
             f"{json.dumps(win)} s, 0.3 m/s; success = no fall within 3 s; "
             f"{meta['n_boot']} bootstrap resamples",
             "", "![polar](contours_polar.png)", "", "![scatter](contours_scatter.png)", "",
             "## Per quarter", "",
             "| quarter | method | trials | no fall | recovered | SVM C, gamma (CV accuracy) | "
             "area [10^3 N^2] (95 % band) |", "|---|---|---|---|---|---|---|"]
    for q in QUARTERS:
        for m, r in res[q].items():
            if m not in ("baseline", "rl"):  # the per-quarter comparisons
                continue
            s = r["svm"]
            svm = ("constant (one outcome only)" if s["constant"] is not None else
                   f"{s['C']:g}, {s['gamma']:g} ({s['cv_accuracy']:.2f})"
                   if s["cv_accuracy"] is not None else f"{s['C']:g}, {s['gamma']:g}")
            lines.append(f"| {q} | {m} | {r['n_trials']} | {r['success']} | {r['recovered']} | "
                         f"{svm} | {r['area'] / 1e3:.0f} ({r['area_band'][0] / 1e3:.0f}-"
                         f"{r['area_band'][1] / 1e3:.0f}) |")
    if all("area_ratio_rl_over_baseline" in res[q] for q in QUARTERS):
        lines += ["", "## RL / baseline area ratio", "",
                  "Over the bootstrap resamples whose baseline area is positive.", "",
                  "| quarter | median | 95 % interval | resamples |", "|---|---|---|---|"]
        for q in QUARTERS:
            a = res[q]["area_ratio_rl_over_baseline"]
            if a["median"] is None:
                lines.append(f"| {q} | n/a (no baseline area) | | 0 |")
            else:
                lines.append(f"| {q} | {a['median']:.2f} | {a['lo']:.2f}-{a['hi']:.2f} | "
                             f"{a['resamples']} |")
    if all("paired" in res[q] for q in QUARTERS):
        lines += ["", "## The same pushes, trial by trial (no fall within 3 s)", "",
                  "Both methods get the same forces, directions and relative onsets; McNemar's "
                  "exact test on the trials only one of them survives.", "",
                  "| quarter | both | baseline only | rl only | neither | p (McNemar) |",
                  "|---|---|---|---|---|---|"]
        for q in QUARTERS:
            pr = res[q]["paired"]
            lines.append(f"| {q} | {pr['both']} | {pr['baseline_only']} | {pr['rl_only']} | "
                         f"{pr['neither']} | {pr['p_mcnemar']:.2g} |")
        lines += ["", "## Does the RL contour enclose the baseline's?", "",
                  "Directions in deg (0 forward, 90 left) where RL's largest recovered force "
                  "is below the baseline's, and where it is below beyond both bootstrap bands.",
                  "", "| quarter | encloses | RL below at | largest shortfall [N] | "
                  "below beyond the bands at |", "|---|---|---|---|---|"]
        for q in QUARTERS:
            e = res[q]["enclosure"]
            lines.append(f"| {q} | {'yes' if e['encloses'] else 'no'} | "
                         f"{_ranges(e['below_deg'])} | {e['largest_shortfall_N']:.0f} | "
                         f"{_ranges(e['below_beyond_band_deg'])} |")
    lines += ["", "## Largest recovered force every 15 deg [N]", "",
              "| quarter | method | " + " | ".join(f"{d:.0f}" for d in DIRECTIONS[::3]) + " |",
              "|---|---|" + "---|" * len(DIRECTIONS[::3])]
    for q in QUARTERS:
        for m, r in res[q].items():
            if m not in ("baseline", "rl"):  # the per-quarter comparisons
                continue
            lines.append(f"| {q} | {m} | " + " | ".join(f"{v:.0f}" for v in
                                                        r["max_force_N"][::3]) + " |")
    if meta.get("engine_check"):
        lines += ["", "## Engine check (plain MuJoCo against MJX, the same trials)", ""]
        lines += ["The MuJoCo trials walk from rest to the onset; the MJX trials branch from a "
                  "recorded walk (module docstring).", ""]
        for m, e in meta["engine_check"].items():
            lines.append(f"- {m}: {e['same']} of {e['n']} trials end the same way (fall or "
                         f"not), {len(e['differing'])} "
                         f"{'differs' if len(e['differing']) == 1 else 'differ'}")
        diff = [(m, d) for m, e in meta["engine_check"].items() for d in e["differing"]]
        if diff:
            lines += ["", "| method | row | quarter | force [N] | direction [deg] | MJX fall "
                      "[s] | MuJoCo fall [s] |", "|---|---|---|---|---|---|---|"]
            cols = (("row", "{}"), ("quarter", "{}"), ("force_N", "{:.0f}"),
                    ("direction_deg", "{:.0f}"), ("mjx_fall_time_s", "{:.2f}"),
                    ("mujoco_fall_time_s", "{:.2f}"))
            for m, d in diff:
                lines.append(f"| {m} | " + " | ".join(
                    "-" if d.get(k) is None else fmt.format(d[k]) for k, fmt in cols) + " |")
    text = "\n".join(lines) + "\n"
    (out_dir / "report.md").write_text(text)
    return text


def engine_records(rows: np.ndarray, pick: np.ndarray, *, mode: str, policy,
                   out_dir: pathlib.Path, key: dict, batch: int = 64, setup=None) -> list:
    """The trial records of ``rows[pick]`` of one method re-run with plain MuJoCo.

    The MuJoCo records are kept in ``out_dir/engine_<mode>.json`` under ``key`` (the check's
    size and seed, the method's quarter windows, the policy's fingerprint) and reused by a
    re-run with the same key; while they run, each finished batch of ``batch`` robots is
    added to ``engine_<mode>.partial.json``, which a re-run takes up. So the check can run in a
    process of its own (``--engine-check-only``) and be reused by a later run.

    Args:
      rows: [N, 3] the method's trials (force_N, direction_deg, onset_s).
      pick: [K] the row indices to check.

    Returns:
      The K MuJoCo trial records, in the order of ``pick``.
    """
    key = json.loads(json_text(dict(key, pick=[int(i) for i in pick], batch=batch)))
    path, part_path = out_dir / f"engine_{mode}.json", out_dir / f"engine_{mode}.partial.json"
    old = json.loads(path.read_text()) if path.is_file() else {}
    if old.get("key") == key:
        mj = old["trials"]
        log.info("engine check %s: %d MuJoCo records reused from %s", mode, len(mj), path)
    else:
        part = json.loads(part_path.read_text()) if part_path.is_file() else {}
        done = ({int(i): r for i, r in part["trials"].items()} if part.get("key") == key
                else {})
        if done:
            log.info("engine check %s: %d MuJoCo records of an interrupted run taken up "
                     "from %s", mode, len(done), part_path)

        def save_partial(idx, recs):
            done.update({int(i): r for i, r in zip(idx, recs, strict=True)})
            write_json_atomic(part_path, dict(key=key, trials={str(i): r
                                                              for i, r in done.items()}))

        t0 = time.perf_counter()
        mj = run_trials(rows[pick], mode=mode, policy=policy, engine="mujoco", batch=batch,
                        resume=done, on_batch=save_partial, setup=setup)
        log.info("engine check %s: %d MuJoCo trials in %.0f s", mode, len(mj),
                 time.perf_counter() - t0)
        write_json_atomic(path, dict(key=key, trials=mj))
        part_path.unlink(missing_ok=True)
    return mj


def compare_engines(rows: np.ndarray, records: list, pick: np.ndarray, planned: list,
                    mj: list) -> dict:
    """The engine check of one method: MJX records against the MuJoCo records ``mj``.

    Args:
      rows: [N, 3] the method's trials; records: their N MJX records; pick: [K] the checked
        rows; planned: the N planned quarters; mj: the K MuJoCo records (``engine_records``).

    Returns:
      ``n``, ``same`` (trials ending the same way: fall or not) and ``differing`` (per
      disagreeing trial: row, quarter, force_N, direction_deg and both engines' fall times,
      None where the robot did not fall).
    """
    diff = [dict(row=int(i), quarter=planned[i], force_N=round(float(rows[i, 0]), 1),
                 direction_deg=round(float(rows[i, 1]), 1),
                 mjx_fell=records[i]["fell"], mujoco_fell=r["fell"],
                 mjx_fall_time_s=records[i].get("fall_time_s"),
                 mujoco_fall_time_s=r.get("fall_time_s"))
            for i, r in zip(pick, mj, strict=True) if r["fell"] != records[i]["fell"]]
    return dict(n=len(pick), same=len(pick) - len(diff), differing=diff)


def _shown_path(path: pathlib.Path) -> str:
    """``path`` relative to the repository root where it lies inside it, else absolute."""
    root = pathlib.Path(__file__).resolve().parent.parent
    try:
        return str(path.resolve().relative_to(root))
    except ValueError:
        return str(path.resolve())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.eval_contours",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", choices=tuple(PRESETS), default=None,
                    help="default: gpu on a GPU, else cpu")
    ap.add_argument("--trials-per-quarter", type=int, default=None)
    ap.add_argument("--methods", type=choice_list("--methods", ("baseline", "rl")),
                    default=["baseline", "rl"])
    ap.add_argument("--policy", type=pathlib.Path, default=None)
    ap.add_argument("--n-boot", type=int, default=None)
    ap.add_argument("--engine-check", type=int, default=None)
    ap.add_argument("--engine-check-only", action="store_true",
                    help="run only the plain-MuJoCo check of --methods and keep its records "
                         "(e.g. beside the MJX trials of the same --out in another process)")
    ap.add_argument("--batch", type=int, default=None,
                    help="robots per batched MJX run (default: the preset's)")
    ap.add_argument("--worker", default=None, metavar="I/N",
                    help="simulate only the MJX batches b with b %% N == I (0 <= I < N), one "
                         "of N processes sharing the same --out; a run without it assembles")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("results/contours"))
    ap.add_argument("--setup", default=None, choices=tuple(config_lib.PRESETS),
                    help="the controller settings of both methods (default: the policy's)")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override one setting of both methods' controller (repeatable)")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    setup_logging(a.quiet)
    preset = a.preset or ("gpu" if jax.default_backend() == "gpu" else "cpu")
    p = PRESETS[preset]
    n = a.trials_per_quarter or p["trials_per_quarter"]
    n_boot = a.n_boot or p["n_boot"]
    k_check = p["engine_check"] if a.engine_check is None else a.engine_check
    batch = a.batch or p["batch"]
    if not 1 <= batch <= 100000:
        ap.error(f"--batch must be in [1, 100000], got {batch}")
    if not 6 <= n <= 100000:
        ap.error(f"--trials-per-quarter must be in [6, 100000], got {n}")
    if not 1 <= n_boot <= 10000:
        ap.error(f"--n-boot must be in [1, 10000], got {n_boot}")
    if not 0 <= k_check <= 100000:
        ap.error(f"--engine-check must be in [0, 100000], got {k_check}")
    if a.engine_check_only and k_check == 0:
        ap.error("--engine-check-only needs --engine-check K with K >= 1 (this preset's is 0)")
    worker = None
    if a.worker is not None:
        try:
            worker = tuple(int(v) for v in a.worker.split("/"))
            assert len(worker) == 2 and 0 <= worker[0] < worker[1] <= 1024
        except (ValueError, AssertionError):
            ap.error(f"--worker must be I/N with integers 0 <= I < N <= 1024, got {a.worker!r}")
        if a.engine_check_only:
            ap.error("--worker shares the MJX trials; it does not apply with "
                     "--engine-check-only")
    pol = None
    rule = str(a.policy) == "rule"
    if "rl" in a.methods or a.policy is not None:
        try:
            pol = (load_policy(a.policy, a.setup or "default", a.set) if rule
                   else Policy.load(a.policy or DEFAULT_POLICY))
        except (FileNotFoundError, ValueError) as e:
            ap.error(str(e))
    # both methods on one controller: the policy's, or the code's defaults without one, or
    # the --setup / --set given (the rule's is already that)
    setup = pol.setup if pol is not None else config_lib.resolve()
    if (a.setup is not None or a.set) and not rule:
        try:
            setup = config_lib.apply_overrides(
                config_lib.resolve(a.setup) if a.setup is not None else setup, a.set)
        except ValueError as e:
            ap.error(str(e))
        if pol is not None:
            pol = pol.with_setup(setup)
    setup_fp = setup_fingerprint(setup)
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    windows, rows, planned = {}, {}, [q for q in QUARTERS for _ in range(n)]
    records = {}
    fp = pol.fingerprint if pol else None

    def same_run(key: dict, ident: dict) -> bool:  # a stored key of this run, windows kept
        return {k: key.get(k) for k in ident} == ident and "windows" in key

    for m in a.methods:
        # a run's identity, whatever machine made it: the policy by its content, the quarter
        # windows those of the walk that made the records
        ident = dict(trials_per_quarter=n, seed=a.seed, start="branch",
                     policy=fp if m == "rl" else None,
                     setup=setup_fp if m == "baseline" else None)
        path = a.out / f"records_{m}.json"
        old = json.loads(path.read_text()) if path.is_file() else {}
        if same_run(old.get("key", {}), ident):
            records[m] = old["trials"]
            windows[m] = {q: tuple(w) for q, w in old["key"]["windows"].items()}
            rows[m] = np.array([[r["force_N"], r["direction_deg"], r["onset_s"]]
                                for r in records[m]])
            log.info("%s: %d trial records reused from %s", m, len(records[m]), path)
            continue
        # the batches of interrupted runs and of workers (records_<m>.partial*.json) are
        # taken up again, those of one walk's quarter windows
        own = a.out / (f"records_{m}.partial.json" if worker is None
                       else f"records_{m}.partial.w{worker[0]}of{worker[1]}.json")
        parts, done, own_done = [], {}, {}
        for part_path in sorted(a.out.glob(f"records_{m}.partial*.json")):
            part = json.loads(part_path.read_text())
            pkey = part.get("key", {})
            if not (same_run(pkey, ident) and pkey.get("batch") == batch):
                continue
            if m in windows and windows[m] != {q: tuple(w) for q, w in pkey["windows"].items()}:
                log.warning("%s: %s has other quarter windows; not taken up", m, part_path)
                continue
            windows[m] = {q: tuple(w) for q, w in pkey["windows"].items()}
            got = {int(i): r for i, r in part["trials"].items()}
            done.update(got)
            parts.append(part_path)
            if part_path == own:
                own_done = got
            if a.engine_check_only:  # only the quarter windows are needed
                log.info("%s: quarter windows read from %s", m, part_path)
            else:
                log.info("%s: %d trial records of an interrupted run taken up from %s", m,
                         len(got), part_path)
        if m not in windows:
            windows[m] = quarter_windows(0.3, pol if m == "rl" else None, setup=setup)
        rows_q = make_rows(windows[m], n, a.seed)
        rows[m] = np.concatenate([rows_q[q] for q in QUARTERS])
        if a.engine_check_only:
            continue
        key = json.loads(json_text(dict(ident, windows=windows[m])))
        # what this process writes to its own partial file: what that file held, and its batches
        mine = dict(own_done)

        def save_partial(idx, recs, mine=mine, key=key, own=own):
            mine.update({int(i): r for i, r in zip(idx, recs, strict=True)})
            write_json_atomic(own, dict(key=dict(key, batch=batch),
                                        trials={str(i): r for i, r in mine.items()}))

        if worker is None:  # the run's own partial file holds everything taken up
            mine.update(done)
        t_m = time.perf_counter()
        recs = run_trials(rows[m], mode=m, policy=pol if m == "rl" else None, start="branch",
                          batch=batch, resume=done, on_batch=save_partial,
                          worker=worker or (0, 1), setup=setup if m == "baseline" else None)
        if worker is not None:
            missing = sum(r is None for r in recs)
            log.info("%s: worker %d of %d done in %.0f s; %d of %d trials are other "
                     "workers'", m, worker[0], worker[1], time.perf_counter() - t_m, missing,
                     len(recs))
            continue
        log.info("%s: %d trials (%d simulated now) in %.0f s", m, len(recs),
                 len(recs) - len(done), time.perf_counter() - t_m)
        for r, q in zip(recs, planned, strict=True):
            r["planned_quarter"] = q
        write_json_atomic(path, dict(key=key, trials=recs))
        for part_path in {*parts, own}:
            part_path.unlink(missing_ok=True)
        records[m] = recs
    if worker is not None:
        print(f"worker {worker[0]} of {worker[1]}: its batches are in {a.out}/records_<method>"
              f".partial.w{worker[0]}of{worker[1]}.json; a run without --worker assembles them")
        return 0
    engine = {}
    if k_check > 0:
        rng = np.random.default_rng(a.seed + 1)
        pick = rng.choice(len(planned), size=min(k_check, len(planned)), replace=False)
        for m in a.methods:
            mj = engine_records(rows[m], pick, mode=m, policy=pol if m == "rl" else None,
                                out_dir=a.out, key=dict(k=k_check, seed=a.seed,
                                                        windows=windows[m],
                                                        policy=fp if m == "rl" else None,
                                                        setup=setup_fp if m == "baseline"
                                                        else None),
                                setup=setup if m == "baseline" else None)
            if not a.engine_check_only:
                engine[m] = compare_engines(rows[m], records[m], pick, planned, mj)
        if a.engine_check_only:
            print(f"wrote the MuJoCo records of {', '.join(a.methods)} to "
                  f"{a.out}/engine_<method>.json")
            return 0
        write_json_atomic(a.out / "engine_check.json", dict(engine=engine))
    res = analyse(records, n_boot=n_boot, seed=a.seed)
    info = run_info()
    meta = dict(info, methods=a.methods, preset=preset, trials_per_quarter=n, n_boot=n_boot,
                seed=a.seed, windows=windows, policy=_shown_path(pol.path) if pol else None,
                policy_fingerprint=fp, setup_fingerprint=setup_fp, batch=batch,
                wall_s=time.perf_counter() - t0, engine_check=engine,
                command="python -m experiments.eval_contours "
                + " ".join(sys.argv[1:] if argv is None else argv),
                finished=datetime.datetime.now(datetime.UTC).isoformat())
    write_json_atomic(a.out / "contours.json", dict(meta=meta, quarters=res))
    figures(res, records, a.out)
    report(res, meta, a.out)
    print(f"wrote {a.out / 'report.md'}, contours.json and the figures")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
