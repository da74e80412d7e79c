"""Two methods' contours on the same pushes: one policy against another, not the baseline.

Usage::

    python -m experiments.compare_contours A_DIR B_DIR [--methods rl,rl] [--names A,B]
        [--n-boot 200] [--seed 0] --out DIR

``eval_contours`` compares a method with the baseline; this compares any two methods' trial
records that it wrote (``A_DIR/records_<method>.json``, e.g. the ``rl`` method of a run with
``--policy rule`` and of a run with a trained policy). The two runs must hold the same pushes
(forces, directions and planned quarters, trial by trial: the same ``--seed`` and
``--trials-per-quarter``); the onsets may differ, as each method's quarter windows come from its
own walk. Per quarter it fits both contours (``eval_contours.analyse``: RBF SVM, bootstrap
bands, areas), and reports the B / A area ratio with its 95 % interval, McNemar's exact test
on the pushes only one of the two survives, and the directions where B's contour lies inside
A's. Where both runs also hold baseline records of the same controller settings, their
agreement trial by trial is reported (a check that the two runs simulated the same pushes on
the same controller). Writes ``OUT/comparison.json``, ``OUT/comparison.md`` and
``OUT/comparison_polar.png``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

from experiments.common import run_info
from experiments.eval_contours import (
    QUARTERS,
    _ranges,
    analyse,
    first_other_push,
    polar_figure,
)
from kangaroo_mjx.results_io import write_json_atomic


def load_records(folder: pathlib.Path, method: str) -> tuple[dict, list]:
    """(key, trial records) of ``folder/records_<method>.json``.

    Raises:
      FileNotFoundError: naming the file where it is missing.
      ValueError: where it is not a records file of ``eval_contours``.
    """
    path = folder / f"records_{method}.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such records file (eval_contours writes "
                                f"records_<method>.json once a method's trials are done)")
    d = json.loads(path.read_text())
    if not isinstance(d, dict) or "trials" not in d or "key" not in d:
        raise ValueError(f"{path}: not a records file of eval_contours (no key and trials)")
    return d["key"], d["trials"]


def check_same_pushes(a: list, b: list, names=("A", "B")) -> None:
    """Raises ValueError unless ``a`` and ``b`` are the same pushes (force, direction,
    planned quarter) in the same order, naming the first trial that differs."""
    if len(a) != len(b):
        raise ValueError(f"{names[0]} holds {len(a)} trials and {names[1]} {len(b)}: not the "
                         f"same pushes (run both with the same --seed and --trials-per-quarter)")
    i = first_other_push(a, b)
    if i is not None:
        x, y = a[i], b[i]
        raise ValueError(f"trial {i} differs: {names[0]} {x['force_N']:.1f} N at "
                         f"{x['direction_deg']:.1f} deg in {x['planned_quarter']}, "
                         f"{names[1]} {y['force_N']:.1f} N at {y['direction_deg']:.1f} "
                         f"deg in {y['planned_quarter']}")


def baseline_agreement(dir_a: pathlib.Path, dir_b: pathlib.Path) -> dict | None:
    """Where both folders hold baseline records: how many trials end the same way (fall or
    not) and whether their keys (the controller's settings, the windows) are equal; else
    None."""
    try:
        ka, ra = load_records(dir_a, "baseline")
        kb, rb = load_records(dir_b, "baseline")
    except (FileNotFoundError, ValueError):
        return None
    check_same_pushes(ra, rb, ("A's baseline", "B's baseline"))
    same = sum(x["fell"] == y["fell"] for x, y in zip(ra, rb, strict=True))
    return dict(n=len(ra), same_outcome=int(same), same_key=ka == kb,
                same_windows=ka.get("windows") == kb.get("windows"))


def compare(rec_a: list, rec_b: list, *, n_boot: int, seed: int) -> dict:
    """Per quarter: both methods' contours (``analyse``'s fields under "A" and "B"), the B / A
    area ratio, the paired outcomes and where B's contour lies inside A's."""
    res = analyse({"baseline": rec_a, "rl": rec_b}, n_boot=n_boot, seed=seed)
    out = {}
    for q in QUARTERS:
        r = res[q]
        pr = r["paired"]
        out[q] = dict(A=r["baseline"], B=r["rl"],
                      area_ratio_B_over_A=r["area_ratio_rl_over_baseline"],
                      paired=dict(both=pr["both"], A_only=pr["baseline_only"],
                                  B_only=pr["rl_only"], neither=pr["neither"],
                                  p_mcnemar=pr["p_mcnemar"]),
                      B_below_A=dict(encloses=r["enclosure"]["encloses"],
                                     below_deg=r["enclosure"]["below_deg"],
                                     largest_shortfall_N=r["enclosure"]["largest_shortfall_N"],
                                     below_beyond_band_deg=r["enclosure"][
                                         "below_beyond_band_deg"]))
    return out


def report(res: dict, meta: dict) -> str:
    a, b = meta["names"]
    lines = [f"# {b} against {a} on the same pushes", "",
             f"- command: `{meta['command']}`",
             f"- commit `{meta['commit']}`, {meta['date']}; {meta['n_boot']} bootstrap "
             f"resamples",
             f"- A = {a}: `{meta['A']}` (records_{meta['methods'][0]}.json); B = {b}: "
             f"`{meta['B']}` (records_{meta['methods'][1]}.json)"]
    agree = meta.get("baseline_agreement")
    if agree is not None:
        lines.append(f"- the two runs' baselines: {agree['same_outcome']} of {agree['n']} trials "
                     f"end the same way; same settings: {'yes' if agree['same_key'] else 'no'}")
    lines += ["", "![polar](comparison_polar.png)", "",
              f"| quarter | no fall, {a} / {b} | area {b} / {a} (95 % interval) | only {a} / "
              f"only {b} (McNemar p) | {b} inside {a} at [deg] (beyond the bands) |",
              "|---|---|---|---|---|"]
    for q in QUARTERS:
        r = res[q]
        ar, pr, e = r["area_ratio_B_over_A"], r["paired"], r["B_below_A"]
        ratio = ("n/a" if ar["median"] is None else
                 f"{ar['median']:.2f} ({ar['lo']:.2f}-{ar['hi']:.2f})")
        lines.append(f"| {q} | {r['A']['success']} / {r['B']['success']} of "
                     f"{r['A']['n_trials']} | {ratio} | {pr['A_only']} / {pr['B_only']} "
                     f"({pr['p_mcnemar']:.2g}) | {_ranges(e['below_deg'])} "
                     f"({_ranges(e['below_beyond_band_deg'])}) |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.compare_contours",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("a_dir", type=pathlib.Path, metavar="A_DIR")
    ap.add_argument("b_dir", type=pathlib.Path, metavar="B_DIR")
    ap.add_argument("--methods", default="rl,rl",
                    help="the records of A and B to compare (baseline or rl), default rl,rl")
    ap.add_argument("--names", default="A,B", help="the two methods' names in the report")
    ap.add_argument("--n-boot", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=pathlib.Path, required=True)
    a = ap.parse_args(argv)
    methods = a.methods.split(",")
    if len(methods) != 2 or any(m not in ("baseline", "rl") for m in methods):
        ap.error(f"--methods must be two of baseline, rl (A's,B's), got {a.methods!r}")
    names = tuple(a.names.split(","))
    if len(names) != 2 or not all(names):
        ap.error(f"--names must be two names A,B, got {a.names!r}")
    if not 1 <= a.n_boot <= 10000:
        ap.error(f"--n-boot must be in [1, 10000], got {a.n_boot}")
    try:
        _, rec_a = load_records(a.a_dir, methods[0])
        _, rec_b = load_records(a.b_dir, methods[1])
        check_same_pushes(rec_a, rec_b, names)
        agree = baseline_agreement(a.a_dir, a.b_dir)
    except (FileNotFoundError, ValueError) as e:
        ap.error(str(e))
    res = compare(rec_a, rec_b, n_boot=a.n_boot, seed=a.seed)
    a.out.mkdir(parents=True, exist_ok=True)
    meta = run_info(command="python -m experiments.compare_contours " + " ".join(
        sys.argv[1:] if argv is None else argv), A=str(a.a_dir), B=str(a.b_dir),
        methods=methods, names=list(names), n_boot=a.n_boot, seed=a.seed,
        baseline_agreement=agree)
    write_json_atomic(a.out / "comparison.json", dict(meta=meta, quarters=res))
    polar_figure(res, [("A", "C0", names[0]), ("B", "C3", names[1])],
                 a.out / "comparison_polar.png")
    text = report(res, meta)
    (a.out / "comparison.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
