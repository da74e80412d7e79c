"""Survival curves of an ``experiments.train_episodes`` result: the fraction of episodes still
going at each time, per method.

Usage::

    python -m experiments.episode_survival RESULT.json [--out results/episode_survival.png]

Per method of ``RESULT.json`` (``baseline``, ``rl``): a solid line, the fraction of episodes
that have not ended by time t [s] (their ``end_time_s``: the environment's ``done`` or, with
``--end-at fall``, the fall); a dashed line, the fraction that have neither ended nor had a
leg-vs-leg contact (``contact_time_s``), which is the ``done`` of the environment. Where the
run was made with ``--end-at done`` the two lines coincide. Printed: per method, the fraction
still going at 2, 4, 6 and 10 s.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import numpy as np

METHODS = (("baseline", "tab:gray"), ("rl", "tab:blue"))


def still_going(end_s, t_s) -> np.ndarray:
    """[T] fraction of the episodes whose end time [s] ``end_s`` [E] lies after each ``t_s``."""
    end = np.asarray(end_s, float)
    if end.ndim != 1 or end.size == 0:
        raise ValueError(f"end_s must be a non-empty [E] array, got shape {end.shape}")
    return (end[None, :] > np.asarray(t_s, float)[:, None]).mean(axis=1)


def curves(result: dict, t_s) -> dict:
    """{method: (ended [T], ended or touched [T])} for the methods in ``result``."""
    out = {}
    for name, _ in METHODS:
        if name not in result:
            continue
        end = np.asarray(result[name]["end_time_s"], float)
        contact = np.asarray([np.inf if c is None else c
                              for c in result[name].get("contact_time_s", [None] * end.size)],
                             float)
        out[name] = (still_going(end, t_s), still_going(np.minimum(end, contact), t_s))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.episode_survival",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("result", type=pathlib.Path, help="a train_episodes output file")
    ap.add_argument("--out", type=pathlib.Path,
                    default=pathlib.Path("results/episode_survival.png"))
    a = ap.parse_args(argv)
    try:
        res = json.loads(a.result.read_text())
    except (OSError, json.JSONDecodeError) as e:
        ap.error(f"{a.result}: not a readable JSON file ({e})")
    if not any(m in res and "end_time_s" in res[m] for m, _ in METHODS):
        ap.error(f"{a.result}: no 'baseline' or 'rl' episodes with end_time_s in it (not a "
                 f"train_episodes result)")
    t_s = np.linspace(0.0, float(res.get("seconds", 20.0)), 1001)
    cv = curves(res, t_s)
    for name, (up, clean) in cv.items():
        marks = ", ".join(f"{t:g} s: {np.interp(t, t_s, up):.2f} / {np.interp(t, t_s, clean):.2f}"
                          for t in (2, 4, 6, 10))
        print(f"{name}: still going / and no leg contact yet at {marks}")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for name, color in METHODS:
        if name in cv:
            up, clean = cv[name]
            ax.step(t_s, up, where="post", color=color, label=f"{name}: not ended")
            ax.step(t_s, clean, where="post", color=color, ls="--",
                    label=f"{name}: not ended, no leg contact")
    last = max(float(np.max(res[m]["end_time_s"])) for m in cv)
    ax.set_xlim(0.0, min(float(res.get("seconds", 20.0)), last + 1.0))
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("time in the episode [s]")
    ax.set_ylabel("fraction of episodes")
    end_at = res.get("end_at", "done")
    ax.set_title(f"{res.get('episodes', '?')} episodes, pushes "
                 f"{res['env']['push_force_min_N']:g}-{res['env']['push_force_max_N']:g} N; "
                 f"an episode ends at {'a fall' if end_at == 'fall' else 'done'}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=120)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
