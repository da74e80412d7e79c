"""RL against the baseline on the training distribution: the same pushed 20 s episodes for both.

Usage::

    python -m experiments.train_episodes [--policy DIR | rule [--setup PRESET]]
        [--set SECTION.KEY=VALUE ...]
        [--episodes 64] [--seconds 20] [--seed 0]
        [--bank-robots 8 | --bank RUN_DIR/bank.npz] [--methods baseline,rl]
        [--push-force MIN_N,MAX_N] [--end-at {done,fall}] [--no-compact]
        [--episode-range START:STOP] [--out results/train_episodes.json]
    python -m experiments.train_episodes --join PART.json [PART.json ...] --out FILE.json
    python -m experiments.train_episodes --merge BASELINE.json RL.json --out FILE.json
    python -m experiments.train_episodes --compare A.json B.json [--names A,B] --out FILE.json

Both methods run ``PushRecoveryEnv`` episodes with the policy's environment settings (pushes of
200-400 N for 0.1 s every 1.5 s in random directions, the first at a random time): the RL
policy in its parametrised mode, the baseline (model-based timing, theta = 0) in baseline mode
on the same controller settings (the policy's ``Policy.setup``).
Episode ``i`` of both starts from the same state-bank entry and draws the same pushes (the
bank entry, the first push time and the push key come from the same reset key; the push key is
split once per step whatever the actions). ``--push-force 200,400`` sets the push force range
[N] instead of the policy's, e.g. to compare a policy trained on other pushes on the paper's
training distribution. An episode ends at a fall or a self-collision (the
environment's ``done``) or after ``--seconds``; with ``--end-at fall`` a self-collision does not end
it (only a fall or a non-finite state does), so that one sees whether the robots whose legs
touch would have gone on walking. Reported per method: the fraction of episodes
that survive, falls per push (falls / pushes started before the episode ended), the number of
self-collisions, the mean time to the end; with both methods, the episode-by-episode
comparison (``paired``: how many RL episodes last longer and shorter, the mean difference with
a bootstrap 95 % interval, the Wilcoxon signed-rank p-value). Per episode: ``end_time_s``,
``contact_time_s``, the time of the first leg-vs-leg contact (null if none), ``fell``,
``self_collision`` and ``episode_pushes`` (pushes started before the end); with ``--end-at
fall`` also the summary's ``contact_then_fell`` (episodes with a contact that later fell) and
``contact_to_fall_s`` (the median time from the contact to that fall). Episodes run in chunks
of 1 s; on the CPU ended episodes leave the batch once it is half empty (``run_episodes``;
off with ``--no-compact``), and the run stops once every episode has ended. The state bank is
recorded with the policy's bank settings and ``--bank-robots`` robots, or, with ``--bank
FILE``, loaded from a training run's cached ``bank.npz`` (the bank the policy was trained
from).

``--episode-range START:STOP`` runs episodes START to STOP - 1 of the ``--episodes`` set (the
reset keys are ``split(PRNGKey(seed), episodes)[START:STOP]``), so that a long run can be made
in parts, e.g. one per command or working day; ``--join`` makes one result of parts of the same
episodes whose ranges tile the set, its summary computed from the parts' per-episode figures
(``wall_s`` their sum; ``parts`` lists each part's range, commit, date, host and wall time).
On the CPU a part runs in batches of at least the CPU group's lanes (``run_episodes``' floor,
64) when it holds that many episodes; measured on one machine in float32
(``docs/benchmarks.md``), the baseline's first 64 episodes of a 1000-episode run end as those
of a 64-episode run, a policy's in 62 of 64, but the baseline's first 8 run as a batch of 8
end otherwise in 6 of 8. So parts of 64 episodes or more come closest to one run of the whole
set; any part holds the same starts and pushes.

``--merge`` makes one result of two runs of one method each (``--methods baseline`` and
``--methods rl`` of the same episodes, e.g. on a machine that allows one method per command),
with the paired comparison.

``--compare A.json B.json`` pairs the "rl" methods of two runs of the same episodes (e.g. the
capture-region rule, ``--policy rule --setup learn``, and a policy trained around it on that
controller): both summaries and the episode-by-episode comparison of B against A
(``paired``, B in the place of RL), named by ``--names``.

``--policy rule`` runs ``region_rule.CaptureRegionRule`` as the "rl" method instead of a policy
folder, on the controller of ``--setup PRESET`` (default: ``learn``,
``evaluate.RULE_DEFAULT_SETUP``) and the cpu
preset's bank settings. ``--set SECTION.KEY=VALUE`` (``config.apply_overrides``) changes a
setting of the method's setup (the rule's ``rule`` section, or the controller a policy acts
through), for both methods.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.stats import wilcoxon

from experiments.common import choice_list, float_list, run_info, setup_logging
from kangaroo_mjx import config as config_lib
from kangaroo_mjx.cpu_batch import cpu_group_size, group_vmap
from kangaroo_mjx.envs.push_recovery import PushRecoveryEnv, actor_observation
from kangaroo_mjx.envs.state_bank import StateBank, record_bank
from kangaroo_mjx.evaluate import load_policy
from kangaroo_mjx.policy import DEFAULT_POLICY
from kangaroo_mjx.region_rule import CaptureRegionRule
from kangaroo_mjx.results_io import write_json_atomic
from kangaroo_mjx.training.train import BankConfig

log = logging.getLogger("kangaroo_mjx.experiments.train_episodes")


# run_episodes' per-episode figures
EPISODE_FIELDS = ("end_step", "contact_step", "fell", "self_collision", "pushes")


def compact_size(n_alive: int, n_lanes: int, min_lanes: int) -> int:
    """The batch to go on with when ``n_alive`` of ``n_lanes`` episodes still run: the
    smallest ``min_lanes * 2^k`` that holds them once they fill at most half the batch
    (``n_lanes`` otherwise, and never below ``min_lanes``), so that a run compiles the chunk
    for a handful of batch sizes only."""
    if n_alive > n_lanes // 2 or n_lanes <= min_lanes:
        return n_lanes
    size = min_lanes
    while size < n_alive:
        size *= 2
    return min(size, n_lanes)


def run_episodes(env, act, keys, n_steps: int, chunk: int = 50, label: str = "",
                 end_at: str = "done", compact: bool | None = None,
                 min_lanes: int | None = None):
    """Per-episode figures (``EPISODE_FIELDS``: end_step, contact_step, fell, self_collision,
    pushes) of ``len(keys)`` episodes, with ``batch_sizes`` (the batch of each chunk run) and
    ``wall_s``.

    ``act(obs) -> action`` ([25] -> [3]); an episode's end_step is the step whose ``done`` ended
    it (``end_at="done"``) or the step of its fall (``end_at="fall"``: a self-collision does not
    end it), ``n_steps`` if none did; contact_step is the step of its first leg-vs-leg contact
    (``n_steps`` if none).

    With ``compact`` the ended episodes leave the batch between chunks: once the running ones
    fill at most half of it, they go on in a batch of ``compact_size`` lanes (padded with ended
    ones, whose state no longer changes), so a run's cost follows the episodes still running
    instead of the longest one. ``min_lanes`` (default: the CPU group of ``group_vmap``, so
    that every group keeps its size and each lane computes as it would in the full batch; 64
    elsewhere) is the smallest batch. ``compact=None`` (the default) compacts on the CPU only,
    where a batch costs in proportion to its lanes; an accelerator runs a thousand lanes in
    about the time of one, and each new batch size would cost a compile.
    """
    if end_at not in ("done", "fall"):
        raise ValueError(f"end_at must be 'done' or 'fall', got {end_at!r}")
    nv = env.sim.m.nv
    if compact is None:
        compact = jax.default_backend() == "cpu"
    if min_lanes is None:
        min_lanes = cpu_group_size(nv) if jax.default_backend() == "cpu" else 64
    reset = jax.jit(group_vmap(env.reset, nv))

    def one_step(carry, _):
        st, alive, end, contact, pushes, k = carry
        alive = alive & (k < n_steps)  # the last chunk may run past the episodes' length
        obs = actor_observation(st.obs)
        nst = env.step(st, act(obs))
        pushes = pushes + jnp.where(alive, nst.metrics["pushes"], 0.0)
        coll = nst.pipeline_state.sim.self_collision
        contact = jnp.where(alive & coll & (contact == n_steps), k + 1, contact)
        stop = nst.done > 0
        if end_at == "fall":  # the done of a contact alone does not stop the episode
            stop = stop & (nst.pipeline_state.sim.fell | ~coll)
        ended = alive & stop
        end = jnp.where(ended, k + 1, end)
        st = jax.tree.map(lambda a, b: jnp.where(alive, a, b), nst, st)
        return (st, alive & ~ended, end, contact, pushes, k + 1), None

    def run_chunk(carry):
        return jax.lax.scan(one_step, carry, None, length=chunk)[0]

    chunk_fn = jax.jit(group_vmap(run_chunk, nv))
    st = reset(keys)
    n = len(keys)
    carry = (st, jnp.ones(n, bool), jnp.full(n, n_steps, jnp.int32),
             jnp.full(n, n_steps, jnp.int32), jnp.zeros(n), jnp.zeros(n, jnp.int32))
    out = dict(end_step=np.zeros(n, np.int64), contact_step=np.zeros(n, np.int64),
               fell=np.zeros(n, bool), self_collision=np.zeros(n, bool), pushes=np.zeros(n),
               batch_sizes=[])
    lanes = np.arange(n)  # the episode each lane of the batch runs

    def record(carry):  # every lane's figures into its episode's slot
        st, _, end, contact, pushes, _ = carry
        sim = st.pipeline_state.sim
        for k, v in zip(EPISODE_FIELDS, (np.minimum(np.asarray(end), n_steps), contact,
                                         sim.fell, sim.self_collision, pushes), strict=True):
            out[k][lanes] = np.asarray(v)

    t0 = time.perf_counter()
    for c in range(0, n_steps, chunk):
        carry = chunk_fn(carry)
        alive = np.asarray(carry[1])
        out["batch_sizes"].append(int(alive.size))
        log.info("[%s] t = %5.1f s  alive %d/%d  batch %d  wall %.0f s", label,
                 (c + chunk) * env.cfg.ticks_per_step * env.sim.dt_s,
                 alive.sum(), n, alive.size, time.perf_counter() - t0)
        if not alive.any():
            break
        size = compact_size(int(alive.sum()), alive.size, min_lanes) if compact else alive.size
        if size < alive.size:
            record(carry)
            sel = np.concatenate([np.flatnonzero(alive),
                                  np.flatnonzero(~alive)[:size - int(alive.sum())]])
            carry = jax.tree.map(lambda x, sel=sel: x[sel], carry)
            lanes = lanes[sel]
    record(carry)
    out["wall_s"] = time.perf_counter() - t0
    return out


def summarize(r: dict, n_steps: int, dt_step_s: float) -> dict:
    """The per-method figures of ``run_episodes``' output (module docstring).

    ``contact_then_fell``: episodes whose first leg contact came before their fall (only
    possible where a contact does not end the episode); ``contact_to_fall_s``: the median time
    [s] from that contact to that fall (None if there is none).
    """
    end = r["end_step"]
    pushes = float(r["pushes"].sum())
    contact = r.get("contact_step", np.full(end.shape, n_steps))
    then_fell = r["fell"] & (contact < end)
    return dict(episodes=int(end.size), survived=int((end >= n_steps).sum()),
                survival_rate=float((end >= n_steps).mean()),
                falls=int(r["fell"].sum()), self_collisions=int(r["self_collision"].sum()),
                pushes=int(pushes), falls_per_push=float(r["fell"].sum() / max(pushes, 1.0)),
                mean_time_s=float(end.mean() * dt_step_s),
                contact_then_fell=int(then_fell.sum()),
                contact_to_fall_s=(float(np.median(end[then_fell] - contact[then_fell])
                                         * dt_step_s) if then_fell.any() else None),
                wall_s=float(r["wall_s"]))


def paired(end_base_s, end_rl_s, *, tie_s: float = 0.01, n_boot: int = 10000,
           seed: int = 0) -> dict:
    """Episode-by-episode comparison of two methods run from the same starts and pushes.

    Args:
      end_base_s, end_rl_s: [E] the time [s] at which each episode ended (its length if it
        survived), episode i of both from the same bank entry and pushes.
      tie_s: episodes whose ends differ by at most this [s] count as the same.
      n_boot: bootstrap resamples of the episodes for the interval of the mean difference.
      seed: seed of the bootstrap.

    Returns:
      ``rl_longer``, ``rl_shorter``, ``same``: episode counts; ``mean_diff_s``: mean of RL's
      end minus the baseline's [s]; ``ci95_s``: its bootstrap 95 % interval (percentiles);
      ``wilcoxon_p``: two-sided Wilcoxon signed-rank p-value of the differences (ties within
      ``tie_s`` dropped; 1.0 when every episode is a tie).
    """

    b, r = np.asarray(end_base_s, float), np.asarray(end_rl_s, float)
    if b.ndim != 1 or b.shape != r.shape or b.size == 0:
        raise ValueError(f"end_base_s and end_rl_s must be two [E] arrays of the same length, "
                         f"E >= 1, got shapes {b.shape} and {r.shape}")
    d = r - b
    rng = np.random.default_rng(seed)
    boot = d[rng.integers(0, d.size, size=(n_boot, d.size))].mean(axis=1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    moved = d[np.abs(d) > tie_s]
    p = float(wilcoxon(moved).pvalue) if moved.size else 1.0
    return dict(rl_longer=int((d > tie_s).sum()), rl_shorter=int((d < -tie_s).sum()),
                same=int((np.abs(d) <= tie_s).sum()), mean_diff_s=float(d.mean()),
                ci95_s=[float(lo), float(hi)], wilcoxon_p=p)


def load_method(policy: pathlib.Path, overrides=(), setup: str = "default"):
    """The "rl" method: a policy folder, or (``policy`` = ``rule``) the capture-region rule on
    the controller of the preset ``setup``; ``overrides`` (``SECTION.KEY=VALUE``) change its
    setup.

    Raises:
      ValueError: for a bad override (naming it), an unknown preset, or a folder that is not a
        policy.
    """
    method = load_policy(policy, setup, overrides)
    if isinstance(method, CaptureRegionRule):
        method.config["bank"] = dataclasses.asdict(BankConfig())
    return method


# header keys, and keys of its env section, that must agree for two runs to hold the same
# episodes (the env's rewards, action range and controller mode do not change them)
SAME_EPISODES = ("episodes", "seconds", "seed", "end_at", "bank", "bank_entries")
SAME_EPISODES_ENV = ("ticks_per_step", "episode_length", "v_ref_mps", "push_force_min_N",
                     "push_force_max_N", "push_duration_s", "push_period_s", "first_push_min_s")


def episode_range(run: dict) -> list[int]:
    """[start, stop) of the episodes a result holds (the whole set for a run without
    ``--episode-range``)."""
    return list(run.get("episode_range", [0, run["episodes"]]))


def parse_range(text: str) -> tuple[int, int]:
    """argparse type of ``--episode-range``: START:STOP, two integers with START < STOP."""
    try:
        start, stop = (int(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--episode-range must be START:STOP (two integers), got {text!r}") from None
    if not 0 <= start < stop:
        raise argparse.ArgumentTypeError(
            f"--episode-range needs 0 <= START < STOP, got {text!r}")
    return start, stop


def _check_same_episodes(a: dict, b: dict, what: str) -> None:
    for k in SAME_EPISODES:
        if a.get(k) != b.get(k):
            raise ValueError(f"the {what} differ in {k}: {a.get(k)!r} against {b.get(k)!r}, "
                             f"so they do not hold the same episodes")
    for k in SAME_EPISODES_ENV:
        x, y = a.get("env", {}).get(k), b.get("env", {}).get(k)
        if x != y:
            raise ValueError(f"the {what} differ in env.{k}: {x!r} against {y!r}")


def _check_same_runs(a: dict, b: dict) -> None:
    """Two whole runs (or parts) of the same episodes: their settings and their range."""
    _check_same_episodes(a, b, "two runs")
    if episode_range(a) != episode_range(b):
        raise ValueError(f"the two runs hold episodes {episode_range(a)} and "
                         f"{episode_range(b)} ([start, stop)), not the same ones")


# per-episode lists of a method's result, in episode order
EPISODE_LISTS = ("end_time_s", "contact_time_s", "fell", "self_collision", "episode_pushes")


def join(parts: list[dict]) -> dict:
    """One result of parts of the same episodes (``--episode-range`` runs, in any order)
    whose ranges tile the whole set: the first part's header without its range, the methods
    every part holds with their per-episode lists joined in episode order and their summaries
    recomputed (``summarize``; ``wall_s`` the parts' sum), and ``parts``.

    Raises:
      ValueError: naming the part whose episodes, policy or range do not fit, or that lacks
        the per-episode figures (``EPISODE_LISTS``) of a method.
    """
    if not parts:
        raise ValueError("no parts to join")
    parts = sorted(parts, key=lambda r: episode_range(r)[0])
    first = parts[0]
    n = first["episodes"]
    for i, r in enumerate(parts):
        _check_same_episodes(first, r, f"parts 0 and {i} (by range)")
        if r.get("policy") != first.get("policy"):
            raise ValueError(f"part {i} (by range) ran policy {r.get('policy')!r}, part 0 "
                             f"{first.get('policy')!r}")
        if "dt_step_s" not in r:
            raise ValueError(f"part {i} (by range) has no dt_step_s: it was written before "
                             "runs kept their per-episode figures; run it again")
    at = 0
    for i, r in enumerate(parts):
        start, stop = episode_range(r)
        if start != at:
            raise ValueError(f"part {i} (by range) holds episodes {start}:{stop}, but the "
                             f"parts before it end at {at} (the parts must tile 0:{n})")
        at = stop
    if at != n:
        raise ValueError(f"the parts end at episode {at}, not at {n} (--episodes)")
    methods = [m for m in ("baseline", "rl") if all(m in r for r in parts)]
    if not methods:
        raise ValueError("no method is held by every part")
    dt = first["dt_step_s"]
    n_steps = int(round(first["seconds"] / dt))
    out = {k: v for k, v in first.items()
           if k not in ("baseline", "rl", "paired", "episode_range")}
    for m in methods:
        lists = {}
        for k in EPISODE_LISTS:
            lists[k] = []
            for i, r in enumerate(parts):
                if k not in r[m]:
                    raise ValueError(f"part {i} (by range) has no per-episode {k} for {m}")
                lists[k] += list(r[m][k])
        contact = np.array([n_steps if c is None else int(round(c / dt))
                            for c in lists["contact_time_s"]])
        arrays = dict(end_step=np.rint(np.asarray(lists["end_time_s"]) / dt).astype(int),
                      contact_step=contact, fell=np.asarray(lists["fell"], bool),
                      self_collision=np.asarray(lists["self_collision"], bool),
                      pushes=np.asarray(lists["episode_pushes"], float),
                      wall_s=sum(r[m]["wall_s"] for r in parts))
        out[m] = {**summarize(arrays, n_steps, dt), **lists}
    out["parts"] = [dict(episode_range=episode_range(r), commit=r.get("commit"),
                         date=r.get("date"), host_cpu=r.get("host_cpu"),
                         device=r.get("device"),
                         wall_s={m: r[m]["wall_s"] for m in methods}) for r in parts]
    if len(methods) == 2:
        out["paired"] = paired(out["baseline"]["end_time_s"], out["rl"]["end_time_s"])
    return out


def merge(baseline: dict, rl: dict) -> dict:
    """One result of two runs of one method each (``--methods baseline``, ``--methods rl``):
    the rl run's header and both methods, with the ``paired`` comparison.

    Raises:
      ValueError: naming the method a run lacks, or the header key in which the two runs'
        episodes differ (``SAME_EPISODES``, ``SAME_EPISODES_ENV``).
    """
    for name, r in (("baseline", baseline), ("rl", rl)):
        if name not in r:
            raise ValueError(f"the {name} file holds no {name} run (methods: "
                             f"{[k for k in ('baseline', 'rl') if k in r]})")
    _check_same_runs(baseline, rl)
    out = {k: v for k, v in rl.items() if k not in ("baseline", "paired")}
    # a baseline taken from a merged file keeps the commit its baseline was run at
    out["baseline_commit"] = baseline.get("baseline_commit", baseline.get("commit"))
    out["baseline"] = baseline["baseline"]
    out["rl"] = rl["rl"]
    out["paired"] = paired(out["baseline"]["end_time_s"], out["rl"]["end_time_s"])
    return out


def compare(a: dict, b: dict, names=("A", "B")) -> dict:
    """One result of two runs' "rl" methods on the same episodes (``--compare``): each run's
    policy, setup, commit and "rl" results under its name, and ``paired``, B's end times
    against A's (``paired``'s ``rl_longer`` counts the episodes B lasts longer).

    Raises:
      ValueError: naming the run that lacks an "rl" method, or the header key in which the two
        runs' episodes differ (``SAME_EPISODES``, ``SAME_EPISODES_ENV``, the episode range).
    """
    if len(names) != 2 or names[0] == names[1]:
        raise ValueError(f"names must be two different names, got {list(names)}")
    for name, r in zip(names, (a, b), strict=True):
        if "rl" not in r:
            raise ValueError(f"the run {name} holds no rl method (methods: "
                             f"{[k for k in ('baseline', 'rl') if k in r]})")
    _check_same_runs(a, b)
    out = {k: a[k] for k in ("episodes", "seconds", "seed", "end_at", "bank", "bank_entries",
                             "dt_step_s") if k in a}
    out.update(episode_range=episode_range(a), names=list(names), env=a.get("env"))
    for name, r in zip(names, (a, b), strict=True):
        out[name] = dict({k: r.get(k) for k in ("policy", "commit", "date", "device",
                                                "overrides", "setup")}, **r["rl"])
    out["paired"] = paired(a["rl"]["end_time_s"], b["rl"]["end_time_s"])
    return out


def add_episode_args(ap, *, episodes: int, seconds: float) -> None:
    """The episode arguments: --episodes, --seconds, --seed, --bank."""
    ap.add_argument("--episodes", type=int, default=episodes)
    ap.add_argument("--seconds", type=float, default=seconds)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bank", type=pathlib.Path, default=None,
                    help="a training run's bank.npz to load instead of recording a bank")


def check_episode_args(ap, a) -> None:
    """Usage errors (``ap.error``) for the arguments of ``add_episode_args``."""
    if not 1 <= a.episodes <= 100000:
        ap.error(f"--episodes must be in [1, 100000], got {a.episodes}")
    if not 0.02 <= a.seconds <= 600:
        ap.error(f"--seconds must be in [0.02, 600] s, got {a.seconds:g}")
    if a.bank is not None and not a.bank.is_file():
        ap.error(f"--bank: no such file {a.bank}")


def episode_bank(ap, bank_file, base, bank_settings: dict, v_ref_mps: float):
    """(state bank, its description for the result header): loaded from ``bank_file``
    (``ap.error`` where it is not a bank of this model), or recorded with ``bank_settings``
    (``BankConfig`` fields) on the baseline sim ``base``."""
    t0 = time.perf_counter()
    if bank_file is not None:
        try:
            bank = StateBank.load_for(bank_file, base)
        except (ValueError, KeyError, OSError) as e:
            ap.error(f"--bank {bank_file}: not a state bank of this model ({e})")
        log.info("state bank: %d walking states loaded from %s", bank.size, bank_file)
        return bank, dict(file=str(bank_file))
    bank = record_bank(base, v_ref_mps=v_ref_mps, **bank_settings)
    log.info("state bank: %d walking states in %.0f s", bank.size, time.perf_counter() - t0)
    return bank, dict(bank_settings)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.train_episodes",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", type=pathlib.Path, default=DEFAULT_POLICY)
    add_episode_args(ap, episodes=64, seconds=20.0)
    ap.add_argument("--bank-robots", type=int, default=8)
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path(
        "results/train_episodes.json"))
    ap.add_argument("--methods", type=choice_list("--methods", ("baseline", "rl")),
                    default=["baseline", "rl"],
                    help="which methods to run (e.g. one per command on a time-limited machine)")
    ap.add_argument("--push-force", type=float_list("--push-force"), default=None,
                    help="MIN_N,MAX_N: the push force range [N] (default: the policy's)")
    ap.add_argument("--end-at", choices=("done", "fall"), default="done",
                    help="what ends an episode: the environment's done (a fall or a "
                         "self-collision), or a fall alone")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override one setting of the method's setup (repeatable)")
    ap.add_argument("--setup", choices=tuple(config_lib.PRESETS), default="default",
                    help="with --policy rule: the preset the rule acts through (a policy "
                         "folder brings its own)")
    ap.add_argument("--no-compact", action="store_true",
                    help="keep ended episodes in the batch on the CPU too (run_episodes' "
                         "compact off)")
    ap.add_argument("--episode-range", type=parse_range, default=None, metavar="START:STOP",
                    help="run episodes START to STOP - 1 of the --episodes set (a part of a "
                         "long run; --join makes one result of the parts)")
    ap.add_argument("--join", nargs="+", type=pathlib.Path, metavar="PART",
                    help="write one result (--out) of parts of the same episodes whose "
                         "--episode-range tile the set, and run nothing")
    ap.add_argument("--merge", nargs=2, type=pathlib.Path, metavar=("BASELINE", "RL"),
                    help="write one result (--out) of a baseline run and an rl run of the "
                         "same episodes, with the paired comparison, and run nothing")
    ap.add_argument("--compare", nargs=2, type=pathlib.Path, metavar=("A", "B"),
                    help="write one result (--out) of two runs' rl methods on the same "
                         "episodes, with B paired against A, and run nothing")
    ap.add_argument("--names", default="A,B", help="with --compare: A's and B's names")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    if sum(bool(x) for x in (a.merge, a.join, a.compare)) > 1:
        ap.error("--merge, --join and --compare are separate commands: join the parts of each "
                 "method first, then merge or compare the results")
    if a.names != "A,B" and not a.compare:
        ap.error("--names names the two runs of --compare; it does nothing without it")
    names = a.names.split(",")
    for opt, files, fn in (("--merge", a.merge, lambda runs: merge(*runs)),
                           ("--join", a.join, join),
                           ("--compare", a.compare, lambda runs: compare(*runs, names))):
        if not files:
            continue
        try:
            out = fn([json.loads(f.read_text()) for f in files])
        except (OSError, ValueError, KeyError) as e:
            ap.error(f"{opt}: {e}")
        write_json_atomic(a.out, out)
        said = out["paired"] if "paired" in out else {
            m: {k: out[m][k] for k in ("episodes", "falls", "mean_time_s")}
            for m in ("baseline", "rl") if m in out}
        print(f"wrote {a.out}: {said}")
        return 0
    if a.push_force is not None and len(a.push_force) != 2:
        ap.error(f"--push-force must be MIN_N,MAX_N, got {a.push_force}")
    check_episode_args(ap, a)
    start, stop = a.episode_range or (0, a.episodes)
    if stop > a.episodes:
        ap.error(f"--episode-range {start}:{stop} runs past the --episodes set (0:{a.episodes})")
    if not 1 <= a.bank_robots <= 4096:
        ap.error(f"--bank-robots must be in [1, 4096], got {a.bank_robots}")
    if a.setup != "default" and str(a.policy) != "rule":
        ap.error("--setup applies to --policy rule; a policy folder brings its own controller "
                 "(change one setting with --set)")
    setup_logging(a.quiet)
    try:
        pol = load_method(a.policy, a.set, a.setup)
    except (FileNotFoundError, ValueError) as e:
        ap.error(str(e))
    cfg = pol.env_cfg
    if a.push_force is not None:  # EnvConfig's own checks give the allowed range
        try:
            cfg = dataclasses.replace(cfg, push_force_min_N=a.push_force[0],
                                      push_force_max_N=a.push_force[1])
        except ValueError as e:
            ap.error(f"--push-force: {e}")
    base = pol.setup.sim(mode="baseline")
    bank, bank_cfg = episode_bank(ap, a.bank, base,
                                  dict(pol.config["bank"], n_robots=a.bank_robots),
                                  cfg.v_ref_mps)
    sim_rl = pol.make_sim(base.m)
    dt_step = cfg.ticks_per_step * base.dt_s
    n_steps = int(round(a.seconds / dt_step))
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.episodes)[start:stop]
    out = run_info(policy=str(a.policy), episodes=a.episodes, seconds=a.seconds, seed=a.seed,
                   end_at=a.end_at, episode_range=[start, stop], dt_step_s=dt_step,
                   overrides=a.set, setup=pol.setup.to_dict(),
                   bank=bank_cfg, bank_entries=bank.size,
                   env=dict(pol.setup.to_dict()["env"], push_force_min_N=cfg.push_force_min_N,
                            push_force_max_N=cfg.push_force_max_N))
    for name, sim, act in (
            ("baseline", base, lambda obs: jnp.zeros(3, obs.dtype)),
            ("rl", sim_rl, lambda obs: jnp.clip(pol.act(obs), -1.0, 1.0))):
        if name not in a.methods:
            continue
        env = PushRecoveryEnv(sim, bank, cfg, pol.setup.rule)
        r = run_episodes(env, act, keys, n_steps, label=name, end_at=a.end_at,
                         compact=False if a.no_compact else None)
        out[name] = summarize(r, n_steps, dt_step)
        out[name]["end_time_s"] = (r["end_step"] * dt_step).round(2).tolist()
        out[name]["contact_time_s"] = [round(c * dt_step, 2) if c < n_steps else None
                                       for c in r["contact_step"].tolist()]
        out[name]["fell"] = r["fell"].tolist()
        out[name]["self_collision"] = r["self_collision"].tolist()
        out[name]["episode_pushes"] = r["pushes"].astype(int).tolist()
        log.info("%s: %s", name, {k: v for k, v in out[name].items()
                                  if k not in EPISODE_LISTS})
        write_json_atomic(a.out, out)
    if "baseline" in out and "rl" in out:
        out["paired"] = paired(out["baseline"]["end_time_s"], out["rl"]["end_time_s"])
        log.info("episode by episode, RL against the baseline: %s", out["paired"])
        write_json_atomic(a.out, out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
