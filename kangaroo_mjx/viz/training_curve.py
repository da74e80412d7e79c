"""The training curve of a PPO run: episode return, episode ends and the reward terms; with a
push curriculum, its cells' force levels and survival.

Usage (draw the figures of a run folder again from its CSV logs)::

    python -m kangaroo_mjx.viz.training_curve RUN_DIR [--out DIR]

writes ``training_curve.png`` (from ``progress.csv``) and, where the run has a push
curriculum, ``curriculum_cells.png`` (from ``curriculum.csv``) into ``--out`` (default
``RUN_DIR``).
"""

from __future__ import annotations

import argparse
import csv
import pathlib
import sys

import numpy as np

from kangaroo_mjx.envs.push_recovery import DIRECTIONS, QUARTERS

TERMS = ("reward/freq", "reward/ss", "reward/reg", "reward/dcm", "reward/fall", "reward/colli")


def _pyplot():
    """matplotlib's pyplot on the file-only backend."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _columns(rows):
    """(env steps [n], a function from a key to its column [n], NaN where a row lacks it)."""
    x = np.array([r["env_steps"] for r in rows], float)

    def col(k):
        return np.array([r.get(k, np.nan) for r in rows], float)

    return x, col


def training_curve(path, rows) -> None:
    """Write a PNG of the run's progress rows (``training.train.CSV_KEYS``) against env steps.

    Panels: the mean return of the episodes that ended in an iteration (and their mean
    length), the fall and self-collision rates per ended episode, the per-step mean of each
    reward term, and, with a push curriculum, the survival of the pushes from the paper's
    range and of the curriculum's, with the curriculum's mean force level.
    """
    if not rows:
        return
    plt = _pyplot()
    x, col = _columns(rows)

    curriculum = np.isfinite(col("push_level_mean_N")).any()
    n = 4 if curriculum else 3
    fig, axs = plt.subplots(n, 1, figsize=(7.5, 2.7 * n), sharex=True)
    axs[0].plot(x, col("episode_return"), color="C0", label="episode return")
    ax0b = axs[0].twinx()
    ax0b.plot(x, col("episode_length"), color="0.6", lw=1, label="episode length [steps]")
    axs[0].set_ylabel("return")
    ax0b.set_ylabel("length [steps]", color="0.4")
    axs[0].legend(loc="upper left", fontsize=8)
    axs[1].plot(x, col("fell_rate"), color="C3", label="falls per ended episode")
    axs[1].plot(x, col("self_collision_rate"), color="C1",
                label="self-collisions per ended episode")
    axs[1].set_ylim(-0.05, 1.05)
    axs[1].legend(fontsize=8)
    for k in TERMS:
        axs[2].plot(x, col(k), label=k[7:])
    axs[2].set_ylabel("per-step reward")
    axs[2].legend(fontsize=8, ncol=3)
    if curriculum:
        axs[3].plot(x, col("push_success_paper"), color="C0",
                    label="pushes of the paper's range survived")
        axs[3].plot(x, col("push_success_curriculum"), color="C2", lw=1,
                    label="curriculum pushes survived")
        axs[3].set_ylim(-0.05, 1.05)
        axs[3].set_ylabel("survival")
        axs[3].legend(loc="upper left", fontsize=8)
        ax3b = axs[3].twinx()
        ax3b.plot(x, col("push_level_mean_N"), color="0.5", ls="--")
        ax3b.set_ylabel("mean curriculum level [N] (dashed)", color="0.4")
    axs[-1].set_xlabel("policy steps")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def pooled_success(pushes, success, window: int) -> np.ndarray:
    """Survival over the last ``window`` iterations, each iteration weighted by its pushes.

    Args:
      pushes: [n] resolved pushes of a cell per iteration.
      success: [n] the fraction of them survived (NaN where none).
      window: iterations pooled (>= 1).

    Returns:
      [n] survived / resolved over iterations ``max(0, i - window + 1) .. i`` (NaN where
      none was resolved).
    """
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    n = np.nan_to_num(np.asarray(pushes, float))
    k = np.where(n > 0, np.nan_to_num(np.asarray(success, float)) * n, 0.0)
    cn, ck = np.cumsum(n), np.cumsum(k)
    lo = np.arange(len(n)) - window
    tot = cn - np.where(lo >= 0, cn[np.maximum(lo, 0)], 0.0)
    won = ck - np.where(lo >= 0, ck[np.maximum(lo, 0)], 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(tot > 0, won / tot, np.nan)


def curriculum_cells(path, rows, window: int = 5) -> None:
    """Write a PNG of the push curriculum's cells over a run (``training.train.CELL_KEYS``
    rows, one per iteration) against env steps: per phase quarter (a row of panels), each
    direction sector's force level [N] (left) and its survival pooled over ``window``
    iterations (right; the curriculum holds it near the dashed 0.5).
    """
    if not rows:
        return
    plt = _pyplot()
    x, col = _columns(rows)

    colors = plt.get_cmap("tab10")(np.arange(len(DIRECTIONS)))
    fig, axs = plt.subplots(len(QUARTERS), 2, figsize=(11, 2.4 * len(QUARTERS)), sharex=True)
    for i, q in enumerate(QUARTERS):
        for d, c in zip(DIRECTIONS, colors, strict=True):
            name = f"cell/{q}/{d}"
            axs[i, 0].plot(x, col(f"{name}/level_N"), color=c, lw=1.2, label=d)
            axs[i, 1].plot(x, pooled_success(col(f"{name}/pushes"), col(f"{name}/success"),
                                             window), color=c, lw=1.2)
        axs[i, 0].set_ylabel(f"{q}: level [N]")
        axs[i, 1].axhline(0.5, color="0.5", ls="--", lw=0.8)
        axs[i, 1].set_ylim(-0.05, 1.05)
        axs[i, 1].set_ylabel("survived")
    axs[0, 0].set_title("force level per direction (toward the swing or stance foot)",
                        fontsize=9)
    axs[0, 1].set_title(f"survival of the cell's pushes, {window} iterations pooled",
                        fontsize=9)
    for ax in axs[-1]:
        ax.set_xlabel("policy steps")
    fig.tight_layout(rect=(0.0, 0.04, 1.0, 1.0))
    fig.legend(*axs[0, 0].get_legend_handles_labels(), loc="lower center",
               ncol=len(DIRECTIONS), fontsize=8, frameon=False)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def read_rows(path) -> list[dict]:
    """The rows of a run's CSV log (``progress.csv``, ``curriculum.csv``) as floats, empty
    fields left out."""
    with pathlib.Path(path).open() as f:
        return [{k: float(v) for k, v in r.items() if v not in ("", None)}
                for r in csv.DictReader(f)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kangaroo_mjx.viz.training_curve",
                                 description="Draw a run folder's training figures again "
                                             "from its CSV logs.")
    ap.add_argument("run_dir", type=pathlib.Path)
    ap.add_argument("--out", type=pathlib.Path, default=None,
                    help="folder for the PNGs (default: RUN_DIR)")
    ap.add_argument("--window", type=int, default=5,
                    help="iterations pooled for a cell's survival (default 5)")
    a = ap.parse_args(argv)
    progress = a.run_dir / "progress.csv"
    if not progress.is_file():
        ap.error(f"{a.run_dir}: no progress.csv (not a training run folder)")
    if a.window < 1:
        ap.error(f"--window must be >= 1, got {a.window}")
    out = a.out or a.run_dir
    out.mkdir(parents=True, exist_ok=True)
    training_curve(out / "training_curve.png", read_rows(progress))
    print(f"wrote {out / 'training_curve.png'}")
    cells = a.run_dir / "curriculum.csv"
    cell_rows = read_rows(cells) if cells.is_file() else []
    if cell_rows:
        curriculum_cells(out / "curriculum_cells.png", cell_rows, a.window)
        print(f"wrote {out / 'curriculum_cells.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
