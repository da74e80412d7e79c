"""The headroom of the action space under several controller variants, on the same trials.

Usage::

    python -m experiments.headroom_table --trials FILE.csv [--trials FILE2.csv ...] --out DIR
        [--variant NAME[@PRESET]:SECTION.KEY=VALUE,...]... [--theta-deg LIST] [--f-hz LIST]
        [--r LIST] [--hold-s 1.0] [--batch N] [--engine {mjx,mujoco}]

For every ``--variant`` (default: one, ``default``, with no override; ``@PRESET`` starts it
from a ``config.PRESETS`` entry instead of ``default``) it runs
``kangaroo_mjx.evaluation.headroom.headroom`` on the trials (those of every ``--trials`` file
in one run, each file summarised apart) with the grid ``--theta-deg x
--f-hz x --r``, keeping of ``--f-hz`` and ``--r`` the values inside the variant's planner
range (``planner.f_min_hz..f_max_hz``, ``planner.r_ss_min..r_ss_max``; the nominal f and r
always). ``--batch`` defaults to the lanes of a variant in two batches (a GPU). Each variant's
result goes to ``DIR/NAME.json`` as it is done (the headroom JSON: trials, summary per file,
grid, setup, with the raw records), and ``DIR/table.md`` holds per trials file one row per
variant: best-of-grid and
baseline survivals, leg contacts, and per quarter the largest push toward the stance side
each survived. A variant whose JSON is in ``DIR`` with the same trials, grid and overrides is
read back instead of run again, its trials and summaries scored again from its raw records
(``rescored``: the current rule of ``headroom.best_of``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import math
import pathlib
import sys
import time

import jax
import numpy as np

from experiments.common import float_list, parse_variant, run_info, setup_logging
from kangaroo_mjx import config as config_lib
from kangaroo_mjx.evaluation import headroom as H
from kangaroo_mjx.evaluation.trials import QUARTERS, TrialFileError, read_trials
from kangaroo_mjx.results_io import write_json_atomic, write_text_atomic

log = logging.getLogger("kangaroo_mjx.evaluate")


def variant_grid(setup, theta_deg, f_hz, r) -> list[tuple[float, float, float]]:
    """The grid of one variant: ``f_hz`` and ``r`` cut to its planner's ranges, with the
    nominal values always in."""
    pc = setup.planner
    fs = sorted({pc.f_nom_hz} | {f for f in f_hz if pc.f_min_hz <= f <= pc.f_max_hz})
    rs = sorted({pc.r_ss_nom} | {x for x in r if pc.r_ss_min <= x <= pc.r_ss_max})
    return H.grid(theta_deg, fs, rs)


def table_row(name: str, summary: dict, n_schedules: int) -> str:
    """One markdown row of a headroom summary: survivals, contacts, and per quarter the
    largest stance-side push survived."""
    a = summary["all"]
    pq = summary["per_quarter_side"]

    def largest(q, k):
        v = pq.get(q, {}).get("stance", {}).get("max_survived_N", {}).get(k)
        return "-" if v is None else f"{v:.0f}"

    n = max(a["n"], 1)
    cells = [name, str(n_schedules), f"{a['n']}",
             f"{a['baseline_survived']} ({100 * a['baseline_survived'] / n:.0f} %)",
             f"{a['best_survived']} ({100 * a['best_survived'] / n:.0f} %)",
             f"{a['best_self_collision']}"]
    cells += [f"{largest(q, 'baseline')} / {largest(q, 'best')}" for q in QUARTERS]
    return "| " + " | ".join(cells) + " |"


HEADER = ("| variant | schedules | trials | baseline survived | best of grid survived | "
          "best: legs touched | " + " | ".join(f"{q} stance side, largest survived "
                                                f"baseline / best [N]" for q in QUARTERS)
          + " |\n|" + " --- |" * (6 + len(QUARTERS)))


def rescored(res: dict, rows: np.ndarray, sched, files, bounds) -> dict:
    """A variant's result with its trials, summary and per-file summaries made again from its
    records (``records.baseline`` [N], ``records.grid`` [N * S]) by ``headroom``'s current
    scoring."""
    trials = H.trial_summary(rows, res["records"]["baseline"], res["records"]["grid"], sched)
    return dict(res, trials=trials, summary=H.summarize(trials),
                per_file=per_file(trials, files, bounds))


def per_file(trials: list[dict], files, bounds) -> dict:
    """The summary of each trials file's part of ``trials`` (``bounds``: their offsets)."""
    return {f: H.summarize(trials[bounds[i]:bounds[i + 1]]) for i, f in enumerate(files)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.headroom_table",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=pathlib.Path, action="append", required=True)
    ap.add_argument("--out", type=pathlib.Path, required=True)
    ap.add_argument("--variant", type=parse_variant, action="append", default=None,
                    metavar="NAME[@PRESET]:SECTION.KEY=VALUE,...")
    ap.add_argument("--theta-deg", type=float_list("--theta-deg", -90.0, 90.0),
                    default=[-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0])
    ap.add_argument("--f-hz", type=float_list("--f-hz", 0.1, 20.0), default=[])
    ap.add_argument("--r", type=float_list("--r", 0.01, 0.99), default=[])
    ap.add_argument("--hold-s", type=float, default=1.0)
    ap.add_argument("--batch", type=int, default=None)
    ap.add_argument("--engine", choices=("mjx", "mujoco"), default="mjx")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(H.attach_list_values(sys.argv[1:] if argv is None else list(argv)))
    if not 0.0 < a.hold_s <= 3.0:
        ap.error(f"--hold-s must be in (0, 3] s, got {a.hold_s:g}")
    if a.batch is not None and not 1 <= a.batch <= 65536:
        ap.error(f"--batch must be in [1, 65536], got {a.batch}")
    variants = [(n.partition("@")[0], n.partition("@")[2] or "default", o)
                for n, o in (a.variant or [("default", [])])]
    names = [n for n, _, _ in variants]
    if len(set(names)) != len(names) or any(not n.replace("-", "").replace("_", "").isalnum()
                                            for n in names):
        ap.error(f"--variant names must be distinct letters, digits, '-' and '_', got {names}")
    try:
        parts = [read_trials(t) for t in a.trials]
        rows = np.concatenate(parts)
        setups = {n: config_lib.resolve(p, o) for n, p, o in variants}
    except (TrialFileError, ValueError) as e:
        ap.error(str(e))
    setup_logging(a.quiet)
    a.out.mkdir(parents=True, exist_ok=True)
    trials_sha = hashlib.sha256(b"".join(t.read_bytes() for t in a.trials)).hexdigest()[:16]
    bounds = np.cumsum([0] + [len(p) for p in parts])
    files = [t.name for t in a.trials]
    lines = {f: [] for f in files}

    def write_table():
        text = "".join(f"### {f}\n\n{HEADER}\n" + "\n".join(lines[f]) + "\n\n" for f in files)
        write_text_atomic(a.out / "table.md", text)
        return text

    def add_rows(name, res):
        for f in files:
            lines[f].append(table_row(name, res["per_file"][f], len(res["grid"])))

    for name, preset, overrides in variants:
        setup = setups[name]
        sched = variant_grid(setup, a.theta_deg, a.f_hz, a.r)
        key = dict(trials_sha256=trials_sha, preset=preset, overrides=overrides,
                   hold_s=a.hold_s, grid=[list(g) for g in sched], engine=a.engine)
        path = a.out / f"{name}.json"
        if path.exists():
            old = json.loads(path.read_text())
            if old.get("key") == key:
                log.info("%s: read back from %s (scored again from its records)", name, path)
                add_rows(name, rescored(old, rows, sched, files, bounds))
                continue
        lanes = len(rows) * (len(sched) + 1)
        batch = a.batch or math.ceil(lanes / 2)
        log.info("%s: %d trials x %d schedules (+ baseline), batches of %d", name, len(rows),
                 len(sched), batch)
        t0 = time.perf_counter()
        res = H.headroom(rows, sched, hold_s=a.hold_s, setup=setup, engine=a.engine,
                         batch=batch)
        out = dict(run_info(command="python -m experiments.headroom_table "
                            + " ".join(sys.argv[1:] if argv is None else argv)),
                   key=key, variant=name, wall_s=time.perf_counter() - t0, batch=batch,
                   grid=[dict(theta_deg=t, f_hz=f, r=r) for t, f, r in sched],
                   trials=res["trials"], summary=res["summary"], setup=setup.to_dict(),
                   per_file=per_file(res["trials"], files, bounds),
                   records=res["records"])
        write_json_atomic(path, out)
        add_rows(name, out)
        log.info("%s: done in %.0f s on %s", name, out["wall_s"], jax.devices()[0].device_kind)
        write_table()
        for f in files:
            print(f"{name}, {f}:\n" + H.table(out["per_file"][f], len(sched)))
    print(write_table())
    return 0


if __name__ == "__main__":
    sys.exit(main())
