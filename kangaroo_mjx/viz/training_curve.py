"""The training curve of a PPO run: episode return, episode ends and the reward terms."""

from __future__ import annotations

import numpy as np

TERMS = ("reward/freq", "reward/ss", "reward/reg", "reward/dcm", "reward/fall", "reward/colli")


def training_curve(path, rows) -> None:
    """Write a PNG of the run's progress rows (``training.train.CSV_KEYS``) against env steps.

    Panels: the mean return of the episodes that ended in an iteration (and their mean
    length), the fall and self-collision rates per ended episode, the per-step mean of each
    reward term, and, with a push curriculum, the survival of the pushes from the paper's
    range and of the curriculum's, with the curriculum's mean force level.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        return
    x = np.array([r["env_steps"] for r in rows], float)

    def col(k):
        return np.array([r.get(k, np.nan) for r in rows], float)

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
