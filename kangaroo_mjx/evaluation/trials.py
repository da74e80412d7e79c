"""Batched push trials: one pushed robot per row, on MJX (batched) or plain MuJoCo.

A trial walks at ``vref_mps`` from rest (the stance keyframe, as ``simulate`` starts), takes
one push of 0.1 s and runs until 3 s after its onset (``SimConfig.recovery_window_s``); its
record says whether the robot fell, recovered (no fall and the step part of the DCM error
settled, as in ``simulate``) or touched its own legs, and in which phase quarter the push came
(``quarter_at``).

``run_trials`` is the dispatcher: it builds the simulation of the method (``trial_sim``: the
baseline, a policy, or constant step parameters held over a window, ``StepSchedule``), cuts
the rows into the same batches every time (sorted by onset, ``batch`` at a time, so a resumed
or shared run simulates the same batches as an uninterrupted one), and hands the batches to one
engine: ``run_batches_mjx`` (a batch sharded over the machine's devices, run in compiled chunks
until every robot has fallen or reached the end of its window; with ``start="branch"`` from the
states of one recorded unpushed walk, ``record_walk``, instead of from rest) or
``run_batches_mujoco`` (the C engine, ``batch`` robots in lock step with the controller
batched: the engine check).

A trial needs a robot that walks to its onset: a walk to branch from that falls, or a robot
that falls before its push, is an error, not a record. The paper's mode (``parametrised``)
holds the nominal timing, which does not absorb the start from rest on this robot (its
unpushed walk falls at about 1.4 s: the first steps need the timing QP's shorter phases);
with ``start="branch"`` its walk is therefore the baseline's, as the state bank's that
training starts from.
"""

from __future__ import annotations

import csv
import logging
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from kangaroo_mjx import config as config_lib
from kangaroo_mjx.controller import PARAMETRISED_MODES, StepSchedule
from kangaroo_mjx.envs.push_recovery import QUARTERS
from kangaroo_mjx.envs.pushes import Pushes
from kangaroo_mjx.envs.runners import ChunkRunner, run_mujoco_batch
from kangaroo_mjx.evaluation.metrics import summarize
from kangaroo_mjx.policy import PolicyDriver

COLUMNS = ("force_N", "direction_deg", "onset_s")
TRIAL_KEYS = ("force_N", "direction_deg", "onset_s", "quarter", "side", "recovered", "fell",
              "fall_time_s", "self_collision", "recovery_time_s")
SIDES = ("stance", "swing", "sagittal")  # side_at
RANGES = dict(force_N=(0.0, 5000.0, "N"), direction_deg=(-360.0, 360.0, "deg"),
              onset_s=(0.0, 120.0, "s"))
MODES = ("baseline", "rl") + PARAMETRISED_MODES
ENGINES = ("mjx", "mujoco")
STARTS = ("rest", "branch")
BRANCH_EVERY_S = 0.02  # spacing of the recorded walking states a branched trial starts from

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


def side_at(log_one, onset_s: float, direction_deg: float) -> str:
    """Where a push at ``onset_s`` points relative to the feet (``SIDES``): ``"stance"`` where
    its lateral part (more than sin 30 deg of it) points to the stance foot's side, ``"swing"``
    where to the other side, else ``"sagittal"``. The stance foot is the one not stepping
    next at the last sample before the onset (``swing_left``; in double support the foot
    that steps next swings). A push toward the stance side must be caught by a step across
    the stance foot, or two steps later."""
    t = np.asarray(log_one.t_s)
    k = max(int(np.searchsorted(t, onset_s + 1e-9)) - 1, 0)
    lateral = math.sin(math.radians(direction_deg))  # + = to the left
    if abs(lateral) <= 0.5:
        return "sagittal"
    stance_left = not bool(np.asarray(log_one.swing_left)[k])
    return "stance" if (lateral > 0) == stance_left else "swing"


def trial_result(log_one, row, sim_cfg, vref_mps: float, quarter: str | None = None,
                 side: str | None = None) -> dict:
    """One trial's record from its robot's log (cut at the end of its window); ``quarter``
    and ``side`` given, or read from the log (which must then start at rest)."""
    force, direction, onset = (float(x) for x in row)
    t_end = onset + sim_cfg.recovery_window_s
    t = np.asarray(log_one.t_s)
    keep = t <= t_end + 1e-6
    cut = jax.tree.map(lambda x: np.asarray(x)[keep], log_one)
    pushes = [(force, direction, onset)] if force > 0 else []
    s = summarize(cut, pushes, sim_cfg, v_ref_W=(vref_mps, 0.0))
    if s["fell"] and s["fall_time_s"] is not None and s["fall_time_s"] < onset:
        raise ValueError(
            f"the robot of the trial ({force:g} N, {direction:g} deg, onset {onset:g} s) fell "
            f"at {s['fall_time_s']:.2f} s, before its push ({sim_cfg.mode} mode): a trial "
            f"needs a robot that walks to its onset (in the parametrised mode the nominal "
            f"timing falls at about 1.4 s from rest; start='branch' walks the baseline)")
    if force > 0:
        p = s["pushes"][0]
        recovered, rec_t = p["recovered"], p["recovery_time_s"]
    else:
        recovered, rec_t = (not s["fell"]) and float(t[keep][-1]) >= t_end - 2e-3, None
    return dict(force_N=force, direction_deg=direction, onset_s=onset,
                quarter=quarter or quarter_at(log_one, onset),
                side=side or side_at(log_one, onset, direction), recovered=bool(recovered),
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


def record_walk(sim, driver, v_ref_W, t_to_s: float, t_from_s: float = 0.0,
                every_s: float = BRANCH_EVERY_S, params=None, runner=None, lanes=None,
                place=None):
    """One unpushed robot walking from rest (as ``simulate`` starts), with its state kept every
    ``every_s`` from ``t_from_s`` on.

    Args:
      sim: the trials' ``WalkingSim``; driver: its ``PolicyDriver`` or None.
      v_ref_W: [2] walking velocity [m/s].
      t_to_s: the walk's end [s]; t_from_s: the first kept state's earliest time [s].
      every_s: spacing of the kept states [s] (whole policy steps with a driver).
      params: the step parameters of a parametrised simulation (the unpushed walk's: nominal).
      runner: a batched ``ChunkRunner`` of ``sim`` with chunks of ``every_s`` to walk in, as
        ``lanes`` identical robots (``lanes`` [int] > 0; lane 0 is kept): the trials' own
        compiled program, where a batch costs about what one robot does (a GPU). None: an
        unbatched runner of its own.
      place: with ``runner``, puts the batched inputs where the trials' are
        (``jax.device_put`` with their sharding), so that the program is the same.

    Returns:
      (times_s [K], states: the SimState / PolicyCarry pytree with a leading [K] axis, log:
      the walk's whole TickLog), ``times_s[k]`` being the time of state ``k``.
    """
    batched = runner is not None
    if batched and abs(runner.n_ticks * sim.dt_s - every_s) > 1e-9:
        raise ValueError(f"the runner's chunks ({runner.n_ticks * sim.dt_s:g} s) must be "
                         f"every_s = {every_s:g} s long")
    runner = runner if batched else ChunkRunner(sim, chunk_s=every_s, driver=driver)
    dt_chunk = runner.n_ticks * sim.dt_s
    kept, times = [], []
    lane0 = (lambda st: jax.tree.map(lambda x: x[0], st)) if batched else (lambda st: st)

    def keep(i, n, st):
        if i * dt_chunk >= t_from_s - 1e-9:
            kept.append(lane0(st))
            times.append(i * dt_chunk)

    s0 = sim.reset() if driver is None else driver.init(sim.reset())
    pushes = Pushes.make([], sim.cfg.max_pushes, *((v_ref_W.dtype,) if batched else ()))
    if t_from_s <= 0.0:
        kept.append(s0)
        times.append(0.0)
    if batched:
        def tile(x):  # strong types, as the trials' inputs (a weak type would recompile)
            x = jnp.asarray(x)
            return jnp.broadcast_to(jnp.asarray(x, dtype=x.dtype), (lanes,) + x.shape)

        s0, v_ref_W, pushes, params = jax.tree.map(tile, (s0, v_ref_W, pushes, params))
        if place is not None:
            s0, v_ref_W, pushes, params = place((s0, v_ref_W, pushes, params))
    _, lg, _ = runner.run(s0, t_to_s, v_ref_W, pushes, params,
                          label="walk for branching", on_chunk=keep,
                          progress_every=max(1, round(0.5 / dt_chunk)))  # a line per 0.5 s
    if not kept:
        raise ValueError(f"no state kept: t_from_s = {t_from_s:g} s is after the walk's end "
                         f"{t_to_s:g} s")
    if batched:
        lg = jax.tree.map(lambda x: x[0], lg)
    fell = np.asarray(lg.fell)
    if fell.any():  # a fallen state cannot start a trial
        t_fall = float(np.asarray(lg.t_s)[np.argmax(fell)])
        raise ValueError(
            f"the unpushed walk to branch from fell at about {t_fall:.2f} s "
            f"({sim.cfg.mode} mode{', policy-driven' if driver is not None else ''}); "
            f"the trials need a walk that reaches {t_to_s:g} s")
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
    onsets_s = np.asarray(onsets_s)
    k = np.clip(np.searchsorted(walk_t, onsets_s + 1e-9) - 1, 0, len(walk_t) - 1)
    return (jax.tree.map(lambda x: x[k], walk_s),
            float(np.max(onsets_s + window_s - np.asarray(walk_t)[k])))


def trial_sim(mode: str, policy=None, setup=None, **sim_kw):
    """(WalkingSim with one push slot, PolicyDriver or None) of a trial method.

    ``"baseline"`` and the parametrised modes run the controller of ``setup`` (default:
    ``config.resolve()``, the code's defaults); ``"rl"`` runs ``policy`` through its own
    simulation (``Policy.make_sim``). ``sim_kw``: other ``SimConfig`` fields.
    """
    if mode == "rl":
        sim = policy.make_sim(max_pushes=1, **sim_kw)
        return sim, PolicyDriver(sim, policy)
    setup = setup if setup is not None else config_lib.resolve()
    return setup.sim(mode=mode, max_pushes=1, **sim_kw), None


def _row_pushes(sub, dtype) -> Pushes:
    return Pushes(force_N=jnp.asarray(sub[:, :1], dtype), dir_deg=jnp.asarray(sub[:, 1:2], dtype),
                  t_onset_s=jnp.asarray(sub[:, 2:3], dtype))


def _take(params, idx, dtype):
    """The rows ``idx`` of a batched ``StepSchedule`` (None stays None)."""
    if params is None:
        return None
    return jax.tree.map(lambda x: jnp.asarray(np.asarray(x)[idx], dtype), params)


def run_batches_mjx(rows, batches, sim, driver, *, vref_mps: float, params=None,
                    chunk_s: float = 0.5, devices=None, start: str = "rest", report=None,
                    size: int | None = None, walk_in_batch: bool | None = None):
    """Simulate ``batches`` (arrays of row indices) in MJX: {row: record}.

    Each batch is padded to ``size`` robots (default: the largest batch's; one compile; a
    padded lane repeats the batch's last row), sharded over ``devices``
    (default ``jax.local_devices()``) along the robot axis, and run until every robot has
    fallen or reached the end of its window. ``report(idx, records)`` is called after each.

    ``walk_in_batch`` (``start="branch"``): record the walk in the trials' own compiled program,
    as a batch of identical robots, with the trials run in chunks of ``BRANCH_EVERY_S``: one
    compile instead of two, at a batch's cost for the walk. None: on accelerators (where a
    batch costs about what one robot does), not on the CPU (where the walk runs unbatched).
    """
    cfg = sim.cfg
    window = cfg.recovery_window_s
    devices = list(jax.local_devices() if devices is None else devices)
    size = size or max(len(b) for b in batches)
    v_ref = jnp.asarray([vref_mps, 0.0], jnp.result_type(float))
    lanes = jax.sharding.NamedSharding(jax.sharding.Mesh(np.asarray(devices), ("robots",)),
                                       jax.sharding.PartitionSpec("robots"))
    if walk_in_batch is None:
        walk_in_batch = devices[0].platform != "cpu"
    # the paper's mode holds the nominal timing, which does not absorb the start from rest
    # (its unpushed walk falls at about 1.4 s): there the walk is the baseline's, as the state
    # bank's that training starts from (envs.state_bank), in a program of its own
    walk_baseline = start == "branch" and driver is None and cfg.mode == "parametrised"
    walk_in_batch = walk_in_batch and start == "branch" and not walk_baseline
    runner = ChunkRunner(sim, chunk_s=BRANCH_EVERY_S if walk_in_batch else chunk_s,
                         batched=True, driver=driver)
    nominal = None
    if params is not None:  # the unpushed walk of a branched start: nominal parameters
        nominal = jax.tree.map(lambda x: jnp.asarray(x[0]), params).replace(
            t_start_s=jnp.asarray(-1.0, v_ref.dtype), t_end_s=jnp.asarray(-1.0, v_ref.dtype))
    if start == "branch":
        walk_sim, walk_params = sim, nominal
        if walk_baseline:
            walk_sim, walk_params = sim.with_mode("baseline"), None
        walk_t, walk_s, walk_log = record_walk(
            walk_sim, driver, v_ref, float(rows[:, 2].max()) + 1e-6,
            t_from_s=max(float(rows[:, 2].min()) - BRANCH_EVERY_S, 0.0), params=walk_params,
            runner=runner if walk_in_batch else None, lanes=size,
            place=lambda tree: jax.device_put(tree, lanes))
        walk_one = jax.tree.map(np.asarray, walk_log)
    out = {}
    for n_b, idx in enumerate(batches):
        n_real = len(idx)
        idx_pad = np.concatenate([idx, np.repeat(idx[-1:], size - n_real)])
        sub = rows[idx_pad]
        pushes = _row_pushes(sub, v_ref.dtype)
        if start == "branch":
            s, seconds = branch_from(walk_t, walk_s, sub[:, 2], window)
        else:
            s = sim.reset(np.tile(sim.keyframe_state()[0], (size, 1)),
                          np.zeros((size, sim.m.nv)))
            if driver is not None:
                s = jax.vmap(driver.init)(s)
            seconds = float(sub[:, 2].max()) + window
        prm = _take(params, idx_pad, v_ref.dtype)
        s, pushes, v_batch, prm = jax.device_put((s, pushes, jnp.tile(v_ref, (size, 1)), prm),
                                                 lanes)
        t_end = sub[:, 2] + window

        def finished(st, t_end=t_end):
            sim_s = getattr(st, "sim", st)
            return bool(np.all(np.asarray(sim_s.fell)
                               | (np.asarray(sim_s.ctl.t_s) >= t_end - 1e-6)))

        _, lg, _ = runner.run(s, seconds, v_batch, pushes, prm, until=finished,
                              label=f"trials batch {n_b + 1}/{len(batches)}",
                              progress_every=max(1, round(0.5 / (runner.n_ticks * sim.dt_s))))
        for j in range(n_real):
            one = jax.tree.map(lambda x, j=j: x[j], lg)
            row = rows[idx[j]]
            q = quarter_at(walk_one, float(row[2])) if start == "branch" else None
            sd = side_at(walk_one, float(row[2]), float(row[1])) if start == "branch" else None
            out[int(idx[j])] = trial_result(one, row, cfg, vref_mps, quarter=q, side=sd)
        if report is not None:
            report(idx, [out[int(i)] for i in idx])
    return out


def run_batches_mujoco(rows, batches, sim, driver, *, vref_mps: float, params=None,
                       report=None):
    """Simulate ``batches`` with plain MuJoCo, ``len(batch)`` robots in lock step from rest
    (``runners.run_mujoco_batch``): {row: record}. ``report`` as for ``run_batches_mjx``."""
    window = sim.cfg.recovery_window_s
    v_ref = jnp.asarray([vref_mps, 0.0], jnp.result_type(float))
    out = {}
    for idx in batches:
        sub = rows[idx]
        logs = run_mujoco_batch(sim, sub[:, 2] + window, v_ref, _row_pushes(sub, v_ref.dtype),
                                driver=driver, params=_take(params, idx, v_ref.dtype),
                                label="trials mujoco")
        for j, lg in enumerate(logs):
            out[int(idx[j])] = trial_result(lg, rows[idx[j]], sim.cfg, vref_mps)
        if report is not None:
            report(idx, [out[int(i)] for i in idx])
    return out


def batch_plan(rows, batch: int) -> list[np.ndarray]:
    """The batches of ``rows``: sorted by onset (stable), ``batch`` at a time, so a batch runs
    no longer than its last row needs; the same for every run of the same rows."""
    order = np.argsort(rows[:, 2], kind="stable")
    return [order[b0:b0 + batch] for b0 in range(0, len(rows), batch)]


def run_trials(rows: np.ndarray, *, mode: str, policy=None, engine: str = "mjx",
               vref_mps: float = 0.3, batch: int | None = None, chunk_s: float = 0.5,
               devices=None, start: str = "rest", resume: dict | None = None,
               on_batch=None, worker: tuple[int, int] = (0, 1), params=None,
               setup=None, walk_in_batch: bool | None = None,
               sim_kw: dict | None = None) -> list:
    """The trial records of ``rows`` ([N, 3] force_N, direction_deg, onset_s), in their order.

    Args:
      mode: ``"baseline"`` (the paper's baseline: model-based timing, theta = 0), ``"rl"``
        (``policy`` chooses f, r and theta every 20 ms) or a parametrised mode
        (``"parametrised_qp"``, ``"parametrised"``: the constant parameters ``params``).
      policy: a ``policy.Policy`` or ``region_rule.CaptureRegionRule`` (``rl`` only).
      engine: ``"mjx"`` (batched) or ``"mujoco"`` (plain MuJoCo, from rest).
      vref_mps: forward walking speed [m/s].
      batch: robots per batched run (default 64 on the CPU, 1024 on a GPU); mjx: rounded up
        to a multiple of the number of devices.
      chunk_s: simulated seconds per compiled chunk (mjx).
      devices: the devices a batch is sharded over (mjx); None = ``jax.local_devices()``.
      start: ``"rest"`` or ``"branch"`` (mjx; module docstring and ``evaluate``'s).
      resume: {row index: record} of an interrupted run of the same rows and settings: a batch
        whose rows are all in it is taken from it instead of simulated.
      on_batch: called as ``on_batch(idx, records)`` after each simulated batch.
      worker: ``(i, n)``: simulate only the batches ``b`` with ``b % n == i``; the records of
        the other batches come from ``resume`` or are None.
      params: a ``controller.StepSchedule`` with leaves [N] (one per row), the parametrised
        modes only.
      setup: the ``config.Setup`` of the baseline and parametrised modes (default: the code's).
      walk_in_batch: mjx, ``start="branch"``: where the walk is recorded
        (``run_batches_mjx``; None: in the trials' program on accelerators only).
      sim_kw: other ``SimConfig`` fields of the trials' simulation (e.g. a shorter
        ``recovery_window_s``, as the tests use).

    Raises:
      ValueError: for an unknown mode, engine or start, a policy without ``rl`` (or ``rl``
        without one), ``params`` without a parametrised mode (or one without), or a bad worker.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if start not in STARTS or (start == "branch" and engine != "mjx"):
        raise ValueError(f"start must be one of {STARTS} ('branch' with engine 'mjx' only), "
                         f"got {start!r}")
    if (mode == "rl") != (policy is not None):
        raise ValueError("a policy is given with mode 'rl' and only then")
    if (mode in PARAMETRISED_MODES) != (params is not None):
        raise ValueError(f"params (a StepSchedule) are given with the modes {PARAMETRISED_MODES} "
                         f"and only then")
    if params is not None and not isinstance(params, StepSchedule):
        raise ValueError(f"params must be a controller.StepSchedule, got {type(params)}")
    w_i, w_n = worker
    if not (isinstance(w_n, int) and isinstance(w_i, int) and 0 <= w_i < w_n):
        raise ValueError(f"worker must be (i, n) with integers 0 <= i < n, got {worker!r}")
    if batch is None:
        batch = 1024 if jax.default_backend() == "gpu" else 64
    if engine == "mjx":
        n_dev = len(jax.local_devices() if devices is None else devices)
        batch = -(-batch // n_dev) * n_dev
    resume = {} if resume is None else resume
    out = [None] * len(rows)
    batches = batch_plan(rows, batch)
    todo = []
    for b, idx in enumerate(batches):
        if all(int(i) in resume for i in idx):
            for i in idx:
                out[int(i)] = resume[int(i)]
        elif b % w_n == w_i:
            todo.append(idx)
    if not todo:
        return out
    n_resumed = sum(r is not None for r in out)
    total = n_resumed + sum(len(idx) for idx in todo)
    done = [n_resumed]
    t0 = time.perf_counter()

    def report(idx, records):
        for i, r in zip(idx, records, strict=True):
            out[int(i)] = r
        if on_batch is not None:
            on_batch(idx, records)
        done[0] += len(idx)
        el = time.perf_counter() - t0
        log.info("[evaluate %s %s] %d/%d trials  wall %.0f s  ETA %.0f s", engine, mode,
                 done[0], total, el, el / max(done[0] - n_resumed, 1) * (total - done[0]))

    sim, driver = trial_sim(mode, policy, setup, **(sim_kw or {}))
    if engine == "mujoco":
        run_batches_mujoco(rows, todo, sim, driver, vref_mps=vref_mps, params=params,
                           report=report)
    else:
        run_batches_mjx(rows, todo, sim, driver, vref_mps=vref_mps, params=params,
                        chunk_s=chunk_s, devices=devices, start=start, report=report,
                        size=batch, walk_in_batch=walk_in_batch)
    return out
