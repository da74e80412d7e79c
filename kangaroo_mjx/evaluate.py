"""Command line: batched push trials, the measurement the baseline and the RL policy are judged by.

Usage::

    python -m kangaroo_mjx.evaluate --mode {baseline,rl} [--policy DIR]
        [--engine {mjx,mujoco}] --trials FILE.csv [--vref 0.3] [--batch N]
        [--start {rest,branch}] [--json]

``FILE.csv`` has the header ``force_N,direction_deg,onset_s`` and one pushed robot per row:
the force magnitude [N] (0 = no push), its direction in the robot's heading frame [deg]
(0 = forward, 90 = left, as in ``simulate``) and its onset [s]. Every robot starts as
``simulate`` starts (the stance keyframe at rest), walks at ``--vref`` [m/s], is pushed once
for 0.1 s at ``onset_s`` and runs until ``onset_s + 3 s`` (``SimConfig.recovery_window_s``).
With ``--engine mjx`` (default) the rows run batched, ``--batch`` robots at a time, sorted by
onset so a batch runs no longer than its last row needs, each batch sharded over the machine's
devices (every GPU), and stopped once every robot of the batch has fallen or reached the end
of its window. ``--start branch`` records one unpushed walk first and starts each trial from
its last recorded state (every 20 ms) before the onset instead of walking from rest, so a trial
simulates at most 3.02 s; the walk is the same, but float32 rounding differs between a batched
and a single robot, and a fall amplifies it (on 32 trials: the same falls and recoveries, fall
times within 0.11 s, the self-collision flag of 4 falling robots different). ``--engine mujoco``
runs the rows with plain MuJoCo (the C engine), the same controller and policy, ``--batch``
robots in lock step with the controller batched (``runners.run_mujoco_batch``).

``--mode rl`` runs the policy (``--policy DIR``, default ``policy.DEFAULT_POLICY``,
``assets/policies/capture-region-bc-path``) through ``policy.PolicyDriver``; ``--mode baseline`` the
model-based step timing with theta = 0.

stdout (with ``--json``) is one JSON object: ``mode``, ``engine``, ``start``, ``policy`` (the
folder, or null), ``vref_mps``, ``device``, ``wall_s``, ``trials`` (per row, in the file's order:
``force_N``, ``direction_deg``, ``onset_s``, ``quarter`` (``DS1``, ``DS2``, ``SS1`` or ``SS2``:
the half of the double or single support the onset falls in, from the phase's start and its
nominal duration), ``recovered``, ``fell``, ``fall_time_s``, ``self_collision``,
``recovery_time_s``) and ``summary`` (``n``, ``recovered``, ``fell``, ``self_collision``, and
the same counts per quarter). ``fell`` and ``self_collision`` count only up to the end of the
row's window; ``recovered`` means what it means in ``simulate`` (no fall and the step part of
the DCM error settled within the window). Without ``--json`` a short table is printed. A bad
file is a usage error that names the row and the column.
"""

from __future__ import annotations

import argparse
import csv
import logging
import math
import pathlib
import sys
import time

import numpy as np

from kangaroo_mjx.results_io import json_text

COLUMNS = ("force_N", "direction_deg", "onset_s")
TRIAL_KEYS = ("force_N", "direction_deg", "onset_s", "quarter", "recovered", "fell",
              "fall_time_s", "self_collision", "recovery_time_s")
QUARTERS = ("DS1", "DS2", "SS1", "SS2")
RANGES = dict(force_N=(0.0, 5000.0, "N"), direction_deg=(-360.0, 360.0, "deg"),
              onset_s=(0.0, 120.0, "s"))

log = logging.getLogger("kangaroo_mjx.evaluate")


class TrialFileError(ValueError):
    """A trials file that cannot be read (the message names the row and the column)."""


def read_trials(path) -> np.ndarray:
    """[N, 3] rows (force_N, direction_deg, onset_s) of a trials CSV file.

    Raises:
      TrialFileError: for a missing file, a wrong header, a row with a missing, extra,
        non-numeric or out-of-range value (naming the row, counted from 1 after the header,
        and the column), or no rows.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise TrialFileError(f"--trials {path}: no such file")
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or [h.strip() for h in header] != list(COLUMNS):
            raise TrialFileError(f"--trials {path}: the header must be {','.join(COLUMNS)}, "
                                 f"got {','.join(header or [])!r}")
        rows = []
        for i, row in enumerate(reader, start=1):
            if not row or all(not c.strip() for c in row):
                continue
            if len(row) != len(COLUMNS):
                raise TrialFileError(f"--trials {path}: row {i} has {len(row)} values, "
                                     f"expected {len(COLUMNS)} ({','.join(COLUMNS)})")
            vals = []
            for col, text in zip(COLUMNS, row, strict=True):
                try:
                    v = float(text)
                except ValueError:
                    raise TrialFileError(f"--trials {path}: row {i}, column {col}: "
                                         f"{text.strip()!r} is not a number") from None
                lo, hi, unit = RANGES[col]
                if not (math.isfinite(v) and lo <= v <= hi):
                    raise TrialFileError(f"--trials {path}: row {i}, column {col}: {v:g} is "
                                         f"outside [{lo:g}, {hi:g}] {unit}")
                vals.append(v)
            rows.append(vals)
    if not rows:
        raise TrialFileError(f"--trials {path}: no trials after the header")
    return np.asarray(rows, float)


def quarter_at(log_one, onset_s: float) -> str:
    """The phase quarter (``QUARTERS``) of one robot's log at ``onset_s``: DS or SS from the
    phase at the last sample before the onset, 1 or 2 from whether the onset is before or after
    the middle of that phase (its start and its nominal duration: the time elapsed plus the
    nominal remaining time ``T_rem_nom_s`` at that sample)."""
    t = np.asarray(log_one.t_s)
    ss = np.asarray(log_one.in_ss).astype(bool)
    k = max(int(np.searchsorted(t, onset_s + 1e-9)) - 1, 0)
    change = np.nonzero(ss[1:k + 1] != ss[:k])[0]
    t_start = float(t[change[-1] + 1]) if change.size else 0.0
    elapsed = float(t[k]) - t_start
    duration = elapsed + float(np.asarray(log_one.T_rem_nom_s)[k])
    half = 1 if (onset_s - t_start) < 0.5 * duration else 2
    return f"{'SS' if ss[k] else 'DS'}{half}"


def trial_result(log_one, row, sim_cfg, vref_mps: float, quarter: str | None = None) -> dict:
    """One trial's record from its robot's log (cut at the end of its window); ``quarter``
    given, or read from the log (which must then start at rest)."""
    import jax

    from kangaroo_mjx.evaluation.metrics import summarize

    force, direction, onset = (float(x) for x in row)
    t_end = onset + sim_cfg.recovery_window_s
    t = np.asarray(log_one.t_s)
    keep = t <= t_end + 1e-6
    cut = jax.tree.map(lambda x: np.asarray(x)[keep], log_one)
    pushes = [(force, direction, onset)] if force > 0 else []
    s = summarize(cut, pushes, sim_cfg, v_ref_W=(vref_mps, 0.0))
    if force > 0:
        p = s["pushes"][0]
        recovered, rec_t = p["recovered"], p["recovery_time_s"]
    else:
        recovered, rec_t = (not s["fell"]) and float(t[keep][-1]) >= t_end - 2e-3, None
    return dict(force_N=force, direction_deg=direction, onset_s=onset,
                quarter=quarter or quarter_at(log_one, onset), recovered=bool(recovered),
                fell=s["fell"], fall_time_s=s["fall_time_s"], self_collision=s["self_collision"],
                recovery_time_s=rec_t)


def summary(trials: list[dict]) -> dict:
    """Counts over the trials, overall and per quarter."""
    def counts(ts):
        return dict(n=len(ts), recovered=sum(t["recovered"] for t in ts),
                    fell=sum(t["fell"] for t in ts),
                    self_collision=sum(t["self_collision"] for t in ts))

    out = counts(trials)
    out["per_quarter"] = {q: counts([t for t in trials if t["quarter"] == q]) for q in QUARTERS}
    return out


STARTS = ("rest", "branch")
BRANCH_EVERY_S = 0.02  # spacing of the recorded walking states a branched trial starts from


def record_walk(sim, driver, v_ref_W, t_to_s: float, t_from_s: float = 0.0,
                every_s: float = BRANCH_EVERY_S):
    """One unpushed robot walking from rest (as ``simulate`` starts), with its state kept every
    ``every_s`` from ``t_from_s`` on.

    Args:
      sim: the trials' ``WalkingSim``; driver: its ``PolicyDriver`` or None.
      v_ref_W: [2] walking velocity [m/s].
      t_to_s: the walk's end [s]; t_from_s: the first kept state's earliest time [s].
      every_s: spacing of the kept states [s] (whole policy steps with a driver).

    Returns:
      (times_s [K], states: the SimState / PolicyCarry pytree with a leading [K] axis, log:
      the walk's whole TickLog), ``times_s[k]`` being the time of state ``k``.
    """
    import jax
    import jax.numpy as jnp

    from kangaroo_mjx.envs.pushes import Pushes
    from kangaroo_mjx.envs.runners import ChunkRunner

    runner = ChunkRunner(sim, chunk_s=every_s, driver=driver)
    dt_chunk = runner.n_ticks * sim.dt_s
    kept, times = [], []

    def keep(i, n, st):
        if i * dt_chunk >= t_from_s - 1e-9:
            kept.append(st)
            times.append(i * dt_chunk)

    s0 = sim.reset() if driver is None else driver.init(sim.reset())
    if t_from_s <= 0.0:
        kept.append(s0)
        times.append(0.0)
    _, lg, _ = runner.run(s0, t_to_s, v_ref_W, Pushes.make([], sim.cfg.max_pushes), None,
                          label="walk for branching", on_chunk=keep,
                          progress_every=max(1, round(0.5 / dt_chunk)))  # a line per 0.5 s
    if not kept:
        raise ValueError(f"no state kept: t_from_s = {t_from_s:g} s is after the walk's end "
                         f"{t_to_s:g} s")
    return np.asarray(times), jax.tree.map(lambda *x: jnp.stack(x), *kept), lg


def branch_from(walk_t, walk_s, onsets_s, window_s: float):
    """The recorded walk's states to start robots pushed at ``onsets_s`` [N] from.

    Args:
      walk_t, walk_s: ``record_walk``'s kept times [K] [s] and states (leading [K] axis).
      onsets_s: [N] push onsets [s]; window_s: how long each runs past its onset [s].

    Returns:
      (states with a leading [N] axis: each the last kept state at or before its onset,
      seconds [s]: how long the batch must run for every robot to reach its onset + window).
    """
    import jax

    onsets_s = np.asarray(onsets_s)
    k = np.clip(np.searchsorted(walk_t, onsets_s + 1e-9) - 1, 0, len(walk_t) - 1)
    return (jax.tree.map(lambda x: x[k], walk_s),
            float(np.max(onsets_s + window_s - np.asarray(walk_t)[k])))


def run_trials(rows: np.ndarray, *, mode: str, policy=None, engine: str = "mjx",
               vref_mps: float = 0.3, batch: int | None = None, chunk_s: float = 0.5,
               devices=None, start: str = "rest", resume: dict | None = None,
               on_batch=None, worker: tuple[int, int] = (0, 1)) -> list:
    """The trial records of ``rows`` ([N, 3] force_N, direction_deg, onset_s), in their order.

    Args:
      mode: ``"baseline"`` or ``"rl"``.
      policy: a ``policy.Policy`` (``rl`` only).
      engine: ``"mjx"`` (batched) or ``"mujoco"`` (plain MuJoCo, ``batch`` robots in lock step
        from rest; ``start`` does not apply).
      vref_mps: forward walking speed [m/s].
      batch: robots per batched run (default 64 on the CPU, 1024 on a GPU); mjx: rounded up
        to a multiple of the number of devices.
      chunk_s: simulated seconds per compiled chunk (mjx).
      devices: the devices a batch is sharded over along its robot axis (mjx); None =
        ``jax.local_devices()`` (every GPU of the machine; one device on a plain CPU).
      start: ``"rest"``: every robot walks from rest to its onset; ``"branch"`` (mjx): one
        unpushed walk is recorded first (``record_walk``) and each trial starts from its last
        state at or before the onset, so a trial simulates at most 3.02 s (the quarter is
        read from the recorded walk's log); see the module docstring for how its outcomes
        compare with ``"rest"``.
      resume: {row index: record} of an interrupted run of the same rows and settings. The
        rows are cut into the same batches every time (sorted by onset, ``batch`` at a time),
        and a batch whose rows are all in ``resume`` is taken from it instead of simulated, so
        the other batches run as they ran before and the records equal an uninterrupted run's.
      on_batch: called as ``on_batch(idx, records)`` after each simulated batch, ``idx`` [b]
        the row indices, ``records`` their records (e.g. to write partial results).
      worker: ``(i, n)``: simulate only the batches ``b`` with ``b % n == i`` (one of ``n``
        processes sharing the work; the batches are cut as without it); the records of the
        other batches come from ``resume`` or are None.

    Either way a batch stops once every robot has fallen or reached the end of its window.
    """
    import jax
    import jax.numpy as jnp

    from kangaroo_mjx.envs.pushes import Pushes
    from kangaroo_mjx.envs.runners import ChunkRunner, run_mujoco_batch
    from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim
    from kangaroo_mjx.policy import PolicyDriver

    if mode not in ("baseline", "rl"):
        raise ValueError(f"mode must be 'baseline' or 'rl', got {mode!r}")
    w_i, w_n = worker
    if not (isinstance(w_n, int) and isinstance(w_i, int) and 0 <= w_i < w_n):
        raise ValueError(f"worker must be (i, n) with integers 0 <= i < n, got {worker!r}")
    if (mode == "rl") != (policy is not None):
        raise ValueError("a policy is given with mode 'rl' and only then")
    out = [None] * len(rows)
    resume = {} if resume is None else resume
    t0 = time.perf_counter()

    def resumed(idx) -> bool:  # the batch's records taken from ``resume`` (then True)
        if not all(int(i) in resume for i in idx):
            return False
        for i in idx:
            out[int(i)] = resume[int(i)]
        return True

    def report(idx, done, total, engine_name):
        if on_batch is not None:
            on_batch(idx, [out[int(i)] for i in idx])
        el = time.perf_counter() - t0
        log.info("[evaluate %s%s] %d/%d trials  wall %.0f s  ETA %.0f s", engine_name, mode,
                 done, total, el, el / max(done - n_resumed, 1) * (total - done))

    if engine not in ("mjx", "mujoco"):
        raise ValueError(f"engine must be 'mjx' or 'mujoco', got {engine!r}")
    if batch is None:
        batch = 1024 if jax.default_backend() == "gpu" else 64
    if engine == "mjx":
        if start not in STARTS:
            raise ValueError(f"start must be one of {STARTS}, got {start!r}")
        devices = list(jax.local_devices() if devices is None else devices)
        batch = -(-batch // len(devices)) * len(devices)
    # the batches: rows sorted by onset, ``batch`` at a time, cut the same way every time;
    # those all in ``resume`` are kept, this worker's share of the others is simulated
    order = np.argsort(rows[:, 2], kind="stable")
    batches = [order[b0:b0 + batch] for b0 in range(0, len(rows), batch)]
    kept = [b for b, idx in enumerate(batches) if resumed(idx)]
    todo = [b for b in range(len(batches)) if b not in kept and b % w_n == w_i]
    n_resumed = sum(batches[b].size for b in kept)
    total = n_resumed + sum(batches[b].size for b in todo)  # this worker's trials
    done = n_resumed
    if not todo:  # everything taken from ``resume`` or left to other workers
        return out
    sim = (policy.make_sim(max_pushes=1) if mode == "rl"
           else WalkingSim(cfg=SimConfig(mode="baseline", max_pushes=1)))
    cfg = sim.cfg
    driver = PolicyDriver(sim, policy) if policy is not None else None
    window = cfg.recovery_window_s
    v_ref = jnp.asarray([vref_mps, 0.0], jnp.result_type(float))

    if engine == "mujoco":
        for b in todo:
            idx = batches[b]
            sub = rows[idx]
            pushes = Pushes(force_N=jnp.asarray(sub[:, :1], v_ref.dtype),
                            dir_deg=jnp.asarray(sub[:, 1:2], v_ref.dtype),
                            t_onset_s=jnp.asarray(sub[:, 2:3], v_ref.dtype))
            logs = run_mujoco_batch(sim, sub[:, 2] + window, v_ref, pushes, driver=driver,
                                    label=f"evaluate mujoco {mode}")
            for j, lg in enumerate(logs):
                out[idx[j]] = trial_result(lg, rows[idx[j]], cfg, vref_mps)
            done += idx.size
            report(idx, done, total, "mujoco ")
        return out
    # the robots of a batch sharded over the devices: the jitted chunks follow their inputs
    lanes = jax.sharding.NamedSharding(jax.sharding.Mesh(np.asarray(devices), ("robots",)),
                                       jax.sharding.PartitionSpec("robots"))
    runner = ChunkRunner(sim, chunk_s=chunk_s, batched=True, driver=driver)
    if start == "branch":
        walk_t, walk_s, walk_log = record_walk(
            sim, driver, v_ref, float(rows[:, 2].max()) + 1e-6,
            t_from_s=max(float(rows[:, 2].min()) - BRANCH_EVERY_S, 0.0))
        walk_one = jax.tree.map(np.asarray, walk_log)
    for b in todo:
        idx = batches[b]
        n_real = idx.size
        idx_pad = np.concatenate([idx, np.repeat(idx[-1:], batch - n_real)])  # one compile
        sub = rows[idx_pad]
        pushes = Pushes(force_N=jnp.asarray(sub[:, :1], v_ref.dtype),
                        dir_deg=jnp.asarray(sub[:, 1:2], v_ref.dtype),
                        t_onset_s=jnp.asarray(sub[:, 2:3], v_ref.dtype))
        if start == "branch":
            s, seconds = branch_from(walk_t, walk_s, sub[:, 2], window)
        else:
            s = sim.reset(np.tile(sim.keyframe_state()[0], (batch, 1)),
                          np.zeros((batch, sim.m.nv)))
            if driver is not None:
                s = jax.vmap(driver.init)(s)
            seconds = float(sub[:, 2].max()) + window
        s, pushes, v_batch = jax.device_put((s, pushes, jnp.tile(v_ref, (batch, 1))), lanes)
        t_end = sub[:, 2] + window

        def finished(st, t_end=t_end):
            sim_s = getattr(st, "sim", st)
            return bool(np.all(np.asarray(sim_s.fell)
                               | (np.asarray(sim_s.ctl.t_s) >= t_end - 1e-6)))

        _, lg, _ = runner.run(s, seconds, v_batch, pushes, None, until=finished,
                              label=f"evaluate {mode} batch {b + 1}/{len(batches)}")
        for j in range(n_real):
            one = jax.tree.map(lambda x, j=j: x[j], lg)
            row = rows[idx[j]]
            q = quarter_at(walk_one, float(row[2])) if start == "branch" else None
            out[idx[j]] = trial_result(one, row, cfg, vref_mps, quarter=q)
        done += n_real
        report(idx, done, total, "")
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m kangaroo_mjx.evaluate",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--mode", choices=("baseline", "rl"), required=True)
    p.add_argument("--policy", type=pathlib.Path, default=None,
                   help="policy folder (--mode rl; default: "
                        "assets/policies/capture-region-bc-path)")
    p.add_argument("--engine", choices=("mjx", "mujoco"), default="mjx")
    p.add_argument("--trials", type=pathlib.Path, required=True,
                   help="CSV with the header force_N,direction_deg,onset_s")
    p.add_argument("--vref", type=float, default=0.3, help="forward walking speed [m/s]")
    p.add_argument("--batch", type=int, default=None,
                   help="robots per batched run (mjx; default 64 on the CPU, 1024 on a GPU)")
    p.add_argument("--start", choices=STARTS, default="rest",
                   help="rest: every robot walks from rest to its onset; branch (mjx): the "
                        "trials start from one recorded walk's states (faster; see the module "
                        "docstring for how the outcomes compare)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv=None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    if not (math.isfinite(a.vref) and -1.0 <= a.vref <= 1.0):
        parser.error(f"--vref must be in [-1, 1] m/s, got {a.vref:g}")
    if a.batch is not None and not 1 <= a.batch <= 65536:
        parser.error(f"--batch must be in [1, 65536], got {a.batch}")
    if a.start == "branch" and a.engine != "mjx":
        parser.error("--start branch applies only with --engine mjx")
    if a.mode == "baseline" and a.policy is not None:
        parser.error("--policy applies only with --mode rl")
    try:
        rows = read_trials(a.trials)
    except TrialFileError as e:
        parser.error(str(e))
    logging.basicConfig(level=logging.WARNING, format="%(message)s", stream=sys.stderr)
    logging.getLogger("kangaroo_mjx").setLevel(logging.WARNING if a.quiet else logging.INFO)

    import jax

    from kangaroo_mjx.policy import DEFAULT_POLICY, Policy

    pol = None
    if a.mode == "rl":
        try:
            pol = Policy.load(a.policy or DEFAULT_POLICY)
        except (FileNotFoundError, ValueError) as e:
            parser.error(str(e))
    t0 = time.perf_counter()
    trials = run_trials(rows, mode=a.mode, policy=pol, engine=a.engine, vref_mps=a.vref,
                        batch=a.batch, start=a.start)
    res = dict(mode=a.mode, engine=a.engine, start=a.start,
               policy=str(pol.path) if pol else None,
               vref_mps=a.vref, device=str(jax.devices()[0].platform),
               wall_s=time.perf_counter() - t0, trials=[{k: t[k] for k in TRIAL_KEYS}
                                                       for t in trials],
               summary=summary(trials))
    if a.json:
        print(json_text(res))
    else:
        s = res["summary"]
        print(f"{a.mode} ({a.engine}): {s['n']} trials, recovered {s['recovered']}, "
              f"fell {s['fell']}, self-collision {s['self_collision']}")
        for q, c in s["per_quarter"].items():
            print(f"  {q}: {c['n']:4d} trials, recovered {c['recovered']:4d}, fell {c['fell']:4d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
