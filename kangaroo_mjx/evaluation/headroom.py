"""Command line: the headroom of the action space, the ceiling any policy of f, r and theta has.

Usage::

    python -m kangaroo_mjx.evaluation.headroom --trials FILE.csv [--theta-deg LIST]
        [--f-hz LIST] [--r LIST] [--hold-s 1.0] [--engine {mjx,mujoco}] [--batch N]
        [--start {branch,rest}] [--setup {default,paper}] [--set SECTION.KEY=VALUE ...]
        [--json] [--out FILE.json]

For every trial of ``FILE.csv`` (the header ``force_N,direction_deg,onset_s`` of
``kangaroo_mjx.evaluate``) it runs the baseline (model-based timing, theta = 0) and every
constant schedule of the grid ``--theta-deg x --f-hz x --r``: the step parameters held from the
push's onset for ``--hold-s`` seconds (``controller.StepSchedule``), the nominal ones before and
after, through the environment's controller mode (``env.controller_mode``: ``parametrised_qp``
by default, ``parametrised`` with ``--setup paper``, whose branched trials start from the
baseline's walk: ``evaluation.trials``), eta-gated as a policy's action is. Every
(trial, schedule) pair is one robot, batched as lanes of ``evaluation.trials.run_trials``; in
``parametrised_qp`` the baseline's trials are lanes of the same batches (the nominal
parameters into the same timing QP are the baseline's law), so one program is compiled.
Success is the evaluator's: no fall within 3 s of the onset. The best schedule of a trial is a
surviving one if there is one (without a leg contact first, then recovered, then the shortest
recovery time), else the one that falls last. So the survival of the best schedules bounds from
below what a policy acting on the same controller could reach on these pushes: it could at
least pick the best constant schedule.

Output (``--json``, or ``--out``): ``{trials: [{force_N, direction_deg, onset_s, quarter,
baseline_fell, survived_schedules, n_schedules, best: {theta_deg, f_hz, r, fell,
recovery_time_s, self_collision}}], summary, grid, setup, ...}``; ``summary`` gives per phase
quarter and per 100 N band the trials, the baseline's survivals and the best schedule's
survivals and leg contacts. Without ``--json`` a table is printed. ``simulate --mode
parametrised_qp --f F --r R --theta DEG --window T0,T1`` replays one schedule on one robot.
"""

from __future__ import annotations

import argparse
import itertools
import logging
import math
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from kangaroo_mjx import config as config_lib
from kangaroo_mjx.controller import StepSchedule
from kangaroo_mjx.evaluation.trials import (
    ENGINES,
    QUARTERS,
    SIDES,
    TrialFileError,
    read_trials,
    run_trials,
)
from kangaroo_mjx.results_io import json_text, tree_commit, write_json_atomic

log = logging.getLogger("kangaroo_mjx.evaluate")
BAND_N = 100.0  # width of the summary's force bands [N]


def grid(theta_deg, f_hz, r) -> list[tuple[float, float, float]]:
    """Every (theta_deg, f_hz, r) of the three lists, theta fastest."""
    return [(t, f, rr) for f, rr, t in itertools.product(f_hz, r, theta_deg)]


def schedule_rows(rows: np.ndarray, schedules, hold_s: float):
    """(rows repeated once per schedule [N * S, 3], the batched ``StepSchedule`` [N * S]): lane
    ``i * S + j`` is trial ``i`` under schedule ``j``, held from its onset for ``hold_s``."""
    n, s = len(rows), len(schedules)
    lanes = np.repeat(rows, s, axis=0)
    sch = np.tile(np.asarray(schedules, float), (n, 1))
    onset = lanes[:, 2]
    params = StepSchedule(f_hz=sch[:, 1], r_ss=sch[:, 2], theta_rad=np.radians(sch[:, 0]),
                          t_start_s=onset, t_end_s=onset + hold_s)
    return lanes, params


def best_of(records: list[dict]) -> int:
    """Index of the best record (module docstring): a survivor if any (without a leg contact,
    then recovered, then the shortest recovery time), else the latest fall."""
    def key(k):
        r = records[k]
        if not r["fell"]:
            rec = r["recovery_time_s"] if r["recovered"] else math.inf
            return (0, r["self_collision"], not r["recovered"], rec)
        return (1, -(r["fall_time_s"] or 0.0))
    return min(range(len(records)), key=key)


def trial_summary(rows, base_recs, grid_recs, schedules) -> list[dict]:
    """One entry per trial (module docstring) from the baseline's records [N] and the grid's
    [N * S] (lane ``i * S + j``)."""
    s = len(schedules)
    out = []
    for i, row in enumerate(rows):
        recs = grid_recs[i * s:(i + 1) * s]
        k = best_of(recs)
        t, f, r = schedules[k]
        b = recs[k]
        out.append(dict(force_N=float(row[0]), direction_deg=float(row[1]),
                        onset_s=float(row[2]), quarter=base_recs[i]["quarter"],
                        side=base_recs[i]["side"],
                        baseline_fell=base_recs[i]["fell"],
                        baseline_self_collision=base_recs[i]["self_collision"],
                        survived_schedules=sum(not x["fell"] for x in recs), n_schedules=s,
                        best=dict(theta_deg=t, f_hz=f, r=r, fell=b["fell"],
                                  recovery_time_s=b["recovery_time_s"],
                                  self_collision=b["self_collision"])))
    return out


def summarize(trials: list[dict]) -> dict:
    """Counts overall, per quarter, per 100 N force band and per quarter and side
    (``evaluation.trials.side_at``): trials, baseline survivals, best schedule survivals and
    the best schedules' leg contacts; ``max_survived_N``: per quarter and side, the largest
    push the baseline's / the best schedule survived (None: none)."""
    def counts(ts):
        return dict(n=len(ts), baseline_survived=sum(not t["baseline_fell"] for t in ts),
                    best_survived=sum(not t["best"]["fell"] for t in ts),
                    best_self_collision=sum(t["best"]["self_collision"] for t in ts))

    bands = sorted({int(t["force_N"] // BAND_N) for t in trials})
    return dict(all=counts(trials),
                per_quarter={q: counts([t for t in trials if t["quarter"] == q])
                             for q in QUARTERS},
                per_band={f"{int(b * BAND_N)}-{int((b + 1) * BAND_N)}": counts(
                    [t for t in trials if int(t["force_N"] // BAND_N) == b]) for b in bands},
                per_quarter_side={q: {sd: dict(counts(ts), max_survived_N=dict(
                    baseline=top(ts, lambda t: not t["baseline_fell"]),
                    best=top(ts, lambda t: not t["best"]["fell"])))
                    for sd in SIDES if (ts := [t for t in trials if t["quarter"] == q
                                               and t["side"] == sd])}
                    for q in QUARTERS})


def top(trials, survived):
    """The largest force of the ``survived`` trials [N], None if there is none."""
    f = [t["force_N"] for t in trials if survived(t)]
    return max(f) if f else None


def headroom(rows: np.ndarray, schedules, *, hold_s: float = 1.0, setup=None,
             engine: str = "mjx", batch: int | None = None, start: str = "branch",
             vref_mps: float = 0.3, walk_in_batch: bool | None = None) -> dict:
    """The headroom of ``rows`` ([N, 3]) over ``schedules`` [(theta_deg, f_hz, r)]: ``{trials,
    summary, records}`` (``records``: the baseline's and the grid's raw trial records).

    In the ``parametrised_qp`` mode the baseline's lanes run in the grid's batches (the
    nominal parameters throughout); ``walk_in_batch`` as for ``evaluation.trials.run_trials``.

    Raises:
      ValueError: for an empty grid or a hold time outside (0, 3] s.
    """
    if not schedules:
        raise ValueError("the grid of schedules is empty")
    if not 0.0 < hold_s <= 3.0:
        raise ValueError(f"hold_s must lie in (0, 3] s, got {hold_s}")
    setup = setup if setup is not None else config_lib.resolve()
    mode = setup.env.controller_mode
    start = start if engine == "mjx" else "rest"
    pc = setup.planner
    # parametrised_qp with the nominal parameters is the baseline's law (the same f, r and
    # theta = 0 into the same timing QP; tests/test_controller.py): its lanes join the grid's
    # program, one compile for both. The paper's parametrised mode pins the timing: apart.
    joined = mode == "parametrised_qp"
    sched = ([(0.0, pc.f_nom_hz, pc.r_ss_nom)] if joined else []) + list(schedules)
    lanes, params = schedule_rows(rows, sched, hold_s)
    if joined:  # the baseline's lanes: an empty window, the nominal parameters throughout
        params = params.replace(t_end_s=np.where(np.arange(len(lanes)) % len(sched) == 0,
                                                 params.t_start_s, params.t_end_s))
    dtype = jnp.result_type(float)
    params = jax.tree.map(lambda x: np.asarray(x, dtype), params)
    recs = run_trials(lanes, mode=mode, params=params, setup=setup, engine=engine,
                      batch=batch, start=start, vref_mps=vref_mps, walk_in_batch=walk_in_batch)
    if joined:
        s = len(sched)
        base = [recs[i * s] for i in range(len(rows))]
        recs = [r for k, r in enumerate(recs) if k % s]
    else:
        base = run_trials(rows, mode="baseline", setup=setup, engine=engine, batch=batch,
                          start=start, vref_mps=vref_mps, walk_in_batch=walk_in_batch)
    trials = trial_summary(rows, base, recs, schedules)
    return dict(trials=trials, summary=summarize(trials),
                records=dict(baseline=base, grid=recs))


def _floats(name, lo, hi):
    def parse(text):
        try:
            vals = [float(x) for x in text.split(",") if x.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be comma-separated numbers, "
                                             f"got {text!r}") from None
        bad = [v for v in vals if not (math.isfinite(v) and lo <= v <= hi)]
        if not vals or bad:
            raise argparse.ArgumentTypeError(f"{name} values must lie in [{lo:g}, {hi:g}], "
                                             f"got {text!r}")
        return vals
    return parse


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m kangaroo_mjx.evaluation.headroom",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=pathlib.Path, required=True,
                   help="CSV with the header force_N,direction_deg,onset_s")
    p.add_argument("--theta-deg", type=_floats("--theta-deg", -90.0, 90.0),
                   default=[-90.0, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0],
                   help="region angles of the grid [deg]")
    p.add_argument("--f-hz", type=_floats("--f-hz", 0.1, 20.0), default=None,
                   help="step frequencies of the grid [Hz] (default: the nominal one)")
    p.add_argument("--r", type=_floats("--r", 0.01, 0.99), default=None,
                   help="single-support ratios of the grid (default: the nominal one)")
    p.add_argument("--hold-s", type=float, default=1.0,
                   help="how long each schedule is held from the onset [s]")
    p.add_argument("--engine", choices=ENGINES, default="mjx")
    p.add_argument("--batch", type=int, default=None,
                   help="robots per batched run (default 64 on the CPU, 1024 on a GPU)")
    p.add_argument("--start", choices=("branch", "rest"), default="branch",
                   help="branch (mjx): the robots start from one recorded walk's states; "
                        "rest: every robot walks from rest (the mujoco engine always does)")
    p.add_argument("--setup", default="default", choices=tuple(config_lib.PRESETS))
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    p.add_argument("--vref", type=float, default=0.3, help="forward walking speed [m/s]")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", type=pathlib.Path, default=None, help="also write the JSON here")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


# options whose comma-separated lists may start with a negative number
LIST_OPTIONS = ("--theta-deg",)


def attach_list_values(argv: list[str]) -> list[str]:
    """``argv`` with ``--theta-deg -90,0,90`` written ``--theta-deg=-90,0,90``: argparse reads
    a value that starts with a minus and is not a single number as an option."""
    def negative(v):
        return len(v) > 1 and v[0] == "-" and (v[1].isdigit() or v[1] == ".")

    out, i = [], 0
    while i < len(argv):
        if argv[i] in LIST_OPTIONS and i + 1 < len(argv) and negative(argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def main(argv=None) -> int:
    parser = build_parser()
    a = parser.parse_args(attach_list_values(sys.argv[1:] if argv is None else list(argv)))
    if not 0.0 < a.hold_s <= 3.0:
        parser.error(f"--hold-s must be in (0, 3] s, got {a.hold_s:g}")
    if a.batch is not None and not 1 <= a.batch <= 65536:
        parser.error(f"--batch must be in [1, 65536], got {a.batch}")
    if not (math.isfinite(a.vref) and -1.0 <= a.vref <= 1.0):
        parser.error(f"--vref must be in [-1, 1] m/s, got {a.vref:g}")
    try:
        rows = read_trials(a.trials)
        setup = config_lib.resolve(a.setup, a.set)
    except (TrialFileError, ValueError) as e:
        parser.error(str(e))
    pc = setup.planner
    schedules = grid(a.theta_deg, a.f_hz or [pc.f_nom_hz], a.r or [pc.r_ss_nom])
    for _, f, r in schedules:
        if not (pc.f_min_hz <= f <= pc.f_max_hz and pc.r_ss_min <= r <= pc.r_ss_max):
            parser.error(f"--f-hz and --r must lie in the planner's [{pc.f_min_hz:g}, "
                         f"{pc.f_max_hz:g}] Hz and [{pc.r_ss_min:g}, {pc.r_ss_max:g}], got "
                         f"f = {f:g}, r = {r:g}")
    logging.basicConfig(level=logging.WARNING, format="%(message)s", stream=sys.stderr)
    logging.getLogger("kangaroo_mjx").setLevel(logging.WARNING if a.quiet else logging.INFO)
    t0 = time.perf_counter()
    res = headroom(rows, schedules, hold_s=a.hold_s, setup=setup, engine=a.engine,
                   batch=a.batch, start=a.start, vref_mps=a.vref)
    out = dict(command="python -m kangaroo_mjx.evaluation.headroom "
               + " ".join(sys.argv[1:] if argv is None else argv),
               commit=tree_commit(), device=str(jax.devices()[0].device_kind),
               wall_s=time.perf_counter() - t0, engine=a.engine, start=a.start,
               hold_s=a.hold_s, mode=setup.env.controller_mode, overrides=a.set,
               grid=[dict(theta_deg=t, f_hz=f, r=r) for t, f, r in schedules],
               trials=res["trials"], summary=res["summary"], setup=setup.to_dict())
    if a.out is not None:
        write_json_atomic(a.out, dict(out, records=res["records"]))
    if a.json:
        print(json_text(out))
    else:
        print(table(out["summary"], len(schedules)))
    return 0


def table(summary: dict, n_schedules: int) -> str:
    """The summary as a text table: survivals of the baseline and of the best of the grid."""
    lines = [f"best of {n_schedules} schedules against the baseline (no fall within 3 s)",
             f"{'':>14s} {'trials':>7s} {'baseline':>9s} {'best':>6s} {'best, legs touched':>19s}"]
    rows = [("all", summary["all"])] + list(summary["per_quarter"].items()) + list(
        summary["per_band"].items())
    rows += [(f"{q} {sd}", c) for q, per in summary["per_quarter_side"].items()
             for sd, c in per.items()]
    for name, c in rows:
        line = (f"{name:>14s} {c['n']:7d} {c['baseline_survived']:9d} "
                f"{c['best_survived']:6d} {c['best_self_collision']:19d}")
        if "max_survived_N" in c:
            m = c["max_survived_N"]
            line += "  largest survived [N]: " + " / ".join(
                "-" if m[k] is None else f"{m[k]:.0f}" for k in ("baseline", "best"))
        lines.append(line)
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
