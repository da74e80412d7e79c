"""Command line (``make train``): train the push-recovery policy with PPO, resumable.

Usage::

    python -m kangaroo_mjx.training.train [--preset {auto,cpu,gpu}] [--setup NAME]
        [--out DIR] [--iterations N] [--resume DIR] [--set SECTION.KEY=VALUE ...]
        [--coordinator HOST:PORT --num-processes N --process-id I]

The configuration has the sections of a ``config.Setup`` (``planner``, ``wbc``, ``controller``,
``env``, ``rule``: the controlled robot and its task, from the named setup ``--setup``:
``default``, the code's defaults, which are the default policy's controller, ``paper``,
the paper's RL mode, ``capacity`` or ``learn``: ``config.PRESETS``) and the training's own:
the PPO settings (``ppo``: ``ppo.PPOConfig``), the state bank's (``bank``: ``BankConfig``)
and the run's length and checkpoint period (``run``: ``RunLength``). ``--preset`` sets the
batch sizes for the machine: ``auto`` (the default) takes ``gpu`` when JAX's default backend
is a GPU, else ``cpu``. ``--set
ppo.learning_rate=1e-4`` overrides one setting of any section (``config.apply_overrides``).

``--set ppo.init_policy=DIR`` starts the actor and the observation normaliser from a policy
folder (``start_from_policy``; e.g. ``training.imitation``'s clone of the capture-region rule)
instead of the near-nominal initial actor; the critic and the optimiser start fresh.

Every ``run.checkpoint_every`` iterations, and on SIGINT or SIGTERM (after the iteration in
progress), the whole training state is written atomically to ``DIR/checkpoint.msgpack``
(``checkpoint.py``), with the resolved configuration in ``DIR/config.json``. ``--resume DIR``
continues that run where it stopped (same parameters, normaliser, optimiser state, environment
states, random key and counters) and refuses a changed configuration, naming what changed;
``--iterations`` is then the run's new total. The ``gpu`` preset writes compact checkpoints
without the environment states (``RunLength.checkpoint_env_state``), so a run can move between
machines as a chain of short resumed runs. The state bank is kept in ``DIR/bank.npz`` (a cache,
not committed): a resume on the same machine loads it instead of recording it again.
Progress: one line per iteration (stderr), a CSV (``DIR/progress.csv``), TensorBoard events
(``DIR/tb``) and the training curve (``DIR/training_curve.png``). With the push curriculum
(``env.push_curriculum``, the ``learn`` setup) the line adds the survival of the pushes from
the paper's range and of the curriculum's, and ``DIR/curriculum.csv`` holds each cell's level,
pushes and survival per iteration (``CELL_KEYS``), drawn in ``DIR/curriculum_cells.png``
(``viz.training_curve.curriculum_cells``).

Devices: the environments are sharded over every device JAX sees (``ppo.PPOTrainer``). Several
processes (hosts) train one run when each is started with ``--coordinator HOST:PORT
--num-processes N --process-id I`` (or ``KANGAROO_COORDINATOR``, ``KANGAROO_NUM_PROCESSES``,
``KANGAROO_PROCESS_ID``): ``training.distributed`` says how; process 0 writes the run folder
and prints the progress.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime
import json
import logging
import math
import pathlib
import signal
import sys
import time

import jax

from kangaroo_mjx import config as config_lib
from kangaroo_mjx.envs.push_recovery import CELL_NAMES, PushRecoveryEnv
from kangaroo_mjx.envs.state_bank import StateBank, record_bank
from kangaroo_mjx.policy import Policy
from kangaroo_mjx.results_io import tree_commit, write_json_atomic
from kangaroo_mjx.training import checkpoint, distributed
from kangaroo_mjx.training.distributed import is_primary
from kangaroo_mjx.training.ppo import PPOConfig, PPOTrainer
from kangaroo_mjx.viz.training_curve import curriculum_cells, read_rows, training_curve

log = logging.getLogger("kangaroo_mjx.training")


@dataclasses.dataclass(frozen=True)
class BankConfig:
    """How the state bank is recorded (``envs.state_bank.record_bank``)."""

    n_robots: int = 8
    seconds: float = 6.0
    t_from_s: float = 2.5
    every_s: float = 0.05
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class RunLength:
    """Length of a run and how often it is checkpointed.

    ``checkpoint_env_state``: whether checkpoints hold the environments' states. With them a
    resumed run is the uninterrupted run, bit for bit (tested), but at 4096 environments they
    made the checkpoint 108 MB; without them it is 1.8 MB for the paper's networks (parameters,
    normaliser, optimiser state, key and counters), small enough to move between machines, and
    a resumed run starts every environment on a fresh episode (drawn from the checkpoint's
    key).
    """

    iterations: int = 100
    checkpoint_every: int = 5
    checkpoint_env_state: bool = True


TRAIN_SECTIONS = ("ppo", "bank", "run")
PRESETS = {
    # the 2-core CPU: 64 environments (one CPU group, see cpu_batch), 5 120 steps per iteration
    "cpu": dict(ppo=dict(num_envs=64, unroll_length=20, batch_size=64, num_minibatches=4,
                         num_updates_per_batch=4),
                run=dict(iterations=100, checkpoint_every=2)),
    # one GPU: 4096 environments, 163 840 steps per iteration
    "gpu": dict(ppo=dict(num_envs=4096, unroll_length=20, batch_size=1024, num_minibatches=8,
                         num_updates_per_batch=4),
                bank=dict(n_robots=64),
                run=dict(iterations=60, checkpoint_every=5, checkpoint_env_state=False)),
}


def resolve_config(preset: str, overrides: list[str], setup: str = "default") -> dict:
    """The resolved configuration: a JSON-able dict with the sections of ``config.Setup``
    (the named ``setup`` and the overrides of its sections) and ``ppo``, ``bank``, ``run``
    (the preset's, then the overrides of those), and the names ``preset`` and ``setup``.

    Raises:
      ValueError: for an unknown preset or setup, section or key, or a bad value (naming it).
    """
    if preset not in PRESETS:
        raise ValueError(f"--preset must be one of {tuple(PRESETS)} or auto, got {preset!r}")
    sections = config_lib.SECTIONS + TRAIN_SECTIONS
    parsed = [(text, config_lib.parse_override(text, sections)) for text in overrides]
    su = config_lib.resolve(setup, [t for t, (sec, _, _) in parsed
                                    if sec in config_lib.SECTIONS])
    cfg = su.to_dict()
    classes = dict(ppo=PPOConfig, bank=BankConfig, run=RunLength)
    objs = {sec: dataclasses.replace(cls(), **PRESETS[preset].get(sec, {}))
            for sec, cls in classes.items()}
    for text, (sec, path, value) in parsed:
        if sec in classes:
            try:
                objs[sec] = config_lib.set_field(sec, objs[sec], path, value)
            except (TypeError, ValueError) as e:
                raise ValueError(f"--set {text!r}: {e}") from None
    for sec, obj in objs.items():
        cfg[sec] = {k: list(v) if isinstance(v, tuple) else v
                    for k, v in dataclasses.asdict(obj).items()}
    cfg["preset"] = preset
    cfg["setup"] = setup
    return cfg


def setup_of(cfg: dict) -> config_lib.Setup:
    """The ``config.Setup`` of a resolved configuration."""
    return config_lib.Setup.from_dict({k: cfg[k] for k in config_lib.SECTIONS if k in cfg})


BANK_FILE = "bank.npz"


def bank_key(cfg: dict) -> dict:
    """What a cached state bank must have been recorded with to be reused: the ``bank``
    settings and the fingerprint of the setup's sections (the controller that walked the
    robots and, in ``env``, their speed), so that a bank is never taken up by another
    controller."""
    setup = {k: cfg[k] for k in config_lib.SECTIONS if k in cfg}
    return dict(cfg["bank"], setup=checkpoint.config_fingerprint(setup))


def build(cfg: dict, run_dir=None):
    """(env, trainer) of a resolved configuration.

    The state bank is recorded (deterministic: seeded), or loaded from ``run_dir/bank.npz``
    where an earlier start of the same run left it with the same ``bank_key`` (a resume on the
    same machine skips the recording); a newly recorded bank is saved there.
    """
    su = setup_of(cfg)
    env_cfg = su.env
    base = su.sim(mode="baseline")
    t0 = time.perf_counter()
    cached = pathlib.Path(run_dir) / BANK_FILE if run_dir is not None else None
    key = bank_key(cfg)
    bank = None
    if cached is not None and cached.is_file():
        try:
            if json.loads(cached.with_suffix(".json").read_text()) != key:
                raise ValueError("recorded with other settings")
            bank = StateBank.load_for(cached, base)
            log.info("state bank: %d walking states loaded from %s", bank.size, cached)
        except (ValueError, OSError, KeyError) as e:
            log.warning("state bank in %s not used (%s): recording it again", cached, e)
            bank = None
    if bank is None:
        bank = record_bank(base, v_ref_mps=env_cfg.v_ref_mps, **cfg["bank"])
        log.info("state bank: %d walking states in %.1f s", bank.size,
                 time.perf_counter() - t0)
        if cached is not None and is_primary():
            bank.save(cached)
            write_json_atomic(cached.with_suffix(".json"), key)
    sim = base.with_mode(env_cfg.controller_mode)
    env = PushRecoveryEnv(sim, bank, env_cfg, su.rule)
    ppo_cfg = PPOConfig(**{k: tuple(v) if isinstance(v, list) else v
                           for k, v in cfg["ppo"].items()})
    return env, PPOTrainer(env, ppo_cfg, env_cfg.episode_length)


class _Stop:
    """SIGINT / SIGTERM set a flag; the loop checkpoints and stops after the iteration."""

    def __init__(self):
        self.signal = None
        self._old = {}

    def __enter__(self):
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum, _frame):
        self.signal = signum
        log.warning("signal %d: stopping after this iteration (a checkpoint follows)", signum)

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)


CSV_KEYS = ("iteration", "env_steps", "wall_s", "steps_per_s", "episode_return",
            "episode_length", "episodes_ended", "fell_rate", "self_collision_rate",
            "pushes_per_episode", "step_reward", "reward/freq", "reward/ss", "reward/reg",
            "reward/dcm", "reward/fall", "reward/colli", "total_loss", "policy_loss", "v_loss",
            "entropy_loss", "kl_mean", "policy_dist_mean_std", "explained_variance",
            "clip_fraction", "touches_per_episode", "push_success_paper",
            "push_success_curriculum", "pushes_resolved_paper", "pushes_resolved_curriculum",
            "push_level_mean_N", "curriculum_settled", "actor_updated")
# the push curriculum's cells, one row per iteration (DIR/curriculum.csv)
CELL_KEYS = ("iteration", "env_steps") + tuple(
    f"cell/{name}/{k}" for name in CELL_NAMES for k in ("level_N", "pushes", "success"))


def train(cfg: dict, run_dir, *, resume: bool = False, commit: str | None = None,
          build_fn=None) -> dict:
    """Run (or continue) the training of ``cfg`` in ``run_dir``; returns the last row.

    ``build_fn(cfg) -> (env, trainer)`` replaces ``build`` (tests train a small environment
    through the same loop).

    Raises:
      FileExistsError: if ``run_dir`` already holds a checkpoint and ``resume`` is False.
      ValueError: if ``resume`` and the checkpoint's configuration differs from ``cfg``.
    """
    run_dir = pathlib.Path(run_dir)
    if checkpoint.exists(run_dir) and not resume:
        raise FileExistsError(f"{run_dir} already holds a run: continue it with --resume "
                              f"{run_dir}, or choose another --out")
    train_cfg = {k: v for k, v in cfg.items() if k != "run"}  # the run length may change
    if resume:
        checkpoint.check_config(run_dir, train_cfg)  # before the (long) build
    env, trainer = (build_fn(cfg) if build_fn else build(cfg, run_dir))
    log.info("%d environments: compiling their reset", trainer.cfg.num_envs)
    t_init = time.perf_counter()
    ts = trainer.init()
    log.info("environments ready in %.0f s; the first iteration compiles the unroll and the "
             "update (minutes on a CPU) before its line", time.perf_counter() - t_init)
    if not resume and cfg["ppo"].get("init_policy"):
        ts = start_from_policy(trainer, ts, cfg)
    wall_before = 0.0
    keep_env = bool(cfg["run"].get("checkpoint_env_state", True))
    if resume:
        if checkpoint.check_config(run_dir, train_cfg).get("env_state", True):
            ts, meta = checkpoint.load(run_dir, ts, train_cfg)
        else:  # a compact checkpoint: fresh episodes from its key
            ts, meta = checkpoint.load(run_dir, ts.replace(env_state=None), train_cfg)
            ts = ts.replace(env_state=trainer.reset_envs(
                jax.random.fold_in(ts.key, int(ts.iteration))))
            log.info("the checkpoint holds no environment states: every environment starts a "
                     "fresh episode")
        ts = trainer.place(ts)  # onto the trainer's devices (sharded environments)
        wall_before = float(meta["wall_s"])
        log.info("resumed %s at iteration %d (%d env steps, %.0f s of training before)",
                 run_dir, int(ts.iteration), int(ts.env_steps), wall_before)
    primary = is_primary()  # with several processes, process 0 alone writes the run folder
    if primary:
        run_dir.mkdir(parents=True, exist_ok=True)
        write_json_atomic(run_dir / "config.json", cfg)
    device = str(jax.devices()[0].device_kind)
    n_iter = int(cfg["run"]["iterations"])
    every = int(cfg["run"]["checkpoint_every"])
    csv_path, cell_path = run_dir / "progress.csv", run_dir / "curriculum.csv"
    rows = _read_rows(csv_path)
    rows = [r for r in rows if int(float(r["iteration"])) <= int(ts.iteration)]
    cell_rows = [r for r in _read_rows(cell_path) if int(r["iteration"]) <= int(ts.iteration)]
    tb = _tensorboard(run_dir) if primary else None
    t_start = time.perf_counter()
    row = rows[-1] if rows else {}

    def meta():
        return dict(config=train_cfg, run=cfg["run"], iteration=int(ts.iteration),
                    env_steps=int(ts.env_steps),
                    wall_s=wall_before + time.perf_counter() - t_start, device=device,
                    commit=commit, date=datetime.datetime.now(datetime.UTC).isoformat(),
                    env_state=keep_env)

    with _Stop() as stop:
        while int(ts.iteration) < n_iter:
            t0 = time.perf_counter()
            ts, m = trainer.iteration(ts)
            m = {k: float(v) for k, v in jax.device_get(m).items()}
            dt = time.perf_counter() - t0
            it = int(ts.iteration)
            row = dict(m, iteration=it, env_steps=int(ts.env_steps),
                       wall_s=wall_before + time.perf_counter() - t_start,
                       steps_per_s=trainer.cfg.steps_per_iteration / dt)
            rows.append(row)
            _log_line(row, n_iter, dt)
            if trainer.curriculum is not None:
                cell_rows.append(row)
            if primary:
                _write_rows(csv_path, rows)
                if cell_rows:
                    _write_rows(cell_path, cell_rows, CELL_KEYS)
            if tb is not None:
                for k in CSV_KEYS[3:]:
                    if k in row and math.isfinite(row[k]):
                        tb.add_scalar(k, row[k], row["env_steps"])
                tb.flush()
            if it % every == 0 or it == n_iter or stop.signal is not None:
                checkpoint.save(run_dir, ts if keep_env else ts.replace(env_state=None),
                                meta())  # (a collective: every process gathers, 0 writes)
                if primary:
                    _curve(run_dir, rows, cell_rows)
            if stop.signal is not None:
                log.warning("stopped at iteration %d; continue with --resume %s", it, run_dir)
                break
    return row


def start_from_policy(trainer, ts, cfg: dict):
    """``ts`` with the actor and the observation normaliser of the policy folder
    ``cfg["ppo"]["init_policy"]``, and a fresh optimiser state (the critic stays fresh).

    Raises:
      ValueError: if the folder is not a policy, or was made for other networks, another
        controller mode or other controller settings than ``cfg``'s, or the run has a
        privileged critic (whose normaliser a policy folder cannot start).
    """
    path = cfg["ppo"]["init_policy"]
    if trainer.privileged:
        raise ValueError("ppo.init_policy cannot start a run with env.privileged_critic = true: "
                         "the policy folder holds no statistics of the critic's inputs")
    try:
        pol = Policy.load(path)
    except FileNotFoundError as e:
        raise ValueError(f"ppo.init_policy: {e}") from None
    for sec, key in (("ppo", "policy_hidden_layer_sizes"), ("ppo", "normalize_observations"),
                     ("env", "controller_mode"), ("env", "theta_max_rad")):
        mine, theirs = cfg[sec][key], pol.config[sec].get(key)
        if (list(mine) if isinstance(mine, (list, tuple)) else mine) != (
                list(theirs) if isinstance(theirs, (list, tuple)) else theirs):
            raise ValueError(f"ppo.init_policy {path}: the policy has {sec}.{key} = {theirs!r}, "
                             f"this run {mine!r}")
    # compared as settings, so a field added since the folder was written counts at its default
    mine = setup_of(cfg)
    for sec in ("planner", "wbc", "controller"):
        if getattr(pol.setup, sec) != getattr(mine, sec):
            raise ValueError(f"ppo.init_policy {path}: the policy acts through other {sec} "
                             f"settings than this run")
    params = ts.params.replace(policy=pol._params)
    log.info("actor and normaliser from %s (fingerprint %s)", path, pol.fingerprint)
    return trainer.place(ts.replace(params=params, normalizer=pol._normalizer,
                                    opt_state=trainer.optimizer.init(params)))


def _log_line(row, n_iter, dt):
    eta = (n_iter - row["iteration"]) * dt
    terms = " ".join(f"{k[7:]} {row.get(k, float('nan')):.3f}" for k in CSV_KEYS[11:17])
    cur = ""
    if "push_success_paper" in row:
        cur = (f"  pushes survived: paper range {row['push_success_paper']:.2f} of "
               f"{row['pushes_resolved_paper']:.0f}, curriculum "
               f"{row['push_success_curriculum']:.2f} at {row['push_level_mean_N']:.0f} N mean")
    log.info("it %d/%d  steps %d  %.0f steps/s  ETA %s  return %.1f (len %.0f, %d ended)  "
             "fall %.2f  colli %.2f  EV %.2f  per-step %s%s", row["iteration"], n_iter,
             row["env_steps"], row["steps_per_s"], _hms(eta),
             row.get("episode_return", float("nan")), row.get("episode_length", float("nan")),
             row.get("episodes_ended", 0), row.get("fell_rate", float("nan")),
             row.get("self_collision_rate", float("nan")),
             row.get("explained_variance", float("nan")), terms, cur)


def _hms(s):
    s = int(max(s, 0))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _read_rows(path):
    """A run's CSV log as ``viz.training_curve.read_rows`` gives it; none if not written yet."""
    return read_rows(path) if path.is_file() else []


def _write_rows(path, rows, keys=CSV_KEYS):
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in keys})
    tmp.replace(path)


def _tensorboard(run_dir):
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        log.warning("tensorboardX is not installed: no TensorBoard log")
        return None
    return SummaryWriter(str(run_dir / "tb"))


def _curve(run_dir, rows, cell_rows):
    """The run's figures: the training curve (episode return, fall / collision rates, reward
    terms over steps) and, with a push curriculum, its cells' levels and survival."""
    training_curve(run_dir / "training_curve.png", rows)
    if cell_rows:
        curriculum_cells(run_dir / "curriculum_cells.png", cell_rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m kangaroo_mjx.training.train",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="auto", help="batch sizes: auto, cpu or gpu")
    ap.add_argument("--setup", default="default", choices=tuple(config_lib.PRESETS),
                    help="the controlled robot and task: default (the default policy's "
                         "controller) or paper (the paper's RL mode)")
    ap.add_argument("--out", type=pathlib.Path, default=None,
                    help="run folder (default: runs/<preset>-<date>)")
    ap.add_argument("--resume", type=pathlib.Path, default=None, help="continue this run")
    ap.add_argument("--iterations", type=int, default=None, help="total iterations of the run")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                    help="several processes: process 0's address (training.distributed)")
    ap.add_argument("--num-processes", type=int, default=None)
    ap.add_argument("--process-id", type=int, default=None)
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    flags = (a.coordinator, a.num_processes, a.process_id)
    try:
        if any(f is not None for f in flags):
            if any(f is None for f in flags):
                raise ValueError("--coordinator, --num-processes and --process-id go together")
            dcfg = distributed.DistributedConfig(*flags)
        else:
            dcfg = distributed.DistributedConfig.from_env()
    except ValueError as e:
        ap.error(str(e))
    distributed.initialize(dcfg)  # before any other JAX call
    # (only the package's own INFO lines: MJX and JAX log device notes at INFO)
    logging.basicConfig(level=logging.WARNING, format="%(message)s", stream=sys.stderr)
    quiet = a.quiet or not distributed.is_primary()  # progress lines from process 0
    logging.getLogger("kangaroo_mjx").setLevel(logging.WARNING if quiet else logging.INFO)
    if a.iterations is not None and a.iterations < 1:
        ap.error(f"--iterations must be >= 1, got {a.iterations}")
    if a.resume is not None:
        cfg_path = a.resume / "config.json"
        if not cfg_path.is_file():
            ap.error(f"--resume {a.resume}: no config.json there (not a run folder)")
        cfg = json.loads(cfg_path.read_text())
        if a.set:
            ap.error("--set cannot change a resumed run's configuration")
        run_dir = a.resume
    else:
        preset = a.preset
        if preset == "auto":
            preset = "gpu" if jax.default_backend() == "gpu" else "cpu"
        try:
            cfg = resolve_config(preset, a.set, a.setup)
        except ValueError as e:
            ap.error(str(e))
        run_dir = a.out or pathlib.Path("runs") / f"{preset}-{datetime.date.today()}"
    if a.iterations is not None:
        cfg["run"]["iterations"] = a.iterations
    try:
        row = train(cfg, run_dir, resume=a.resume is not None, commit=_commit())
    except (FileExistsError, FileNotFoundError, ValueError) as e:
        ap.error(str(e))
    log.info("run folder: %s (last iteration %s)", run_dir, row.get("iteration"))
    return 0


def _commit():
    """The source commit (``results_io.tree_commit``: ``KANGAROO_COMMIT`` if set, else the
    tree's short commit, ``-dirty`` where tracked files differ)."""
    return tree_commit()


if __name__ == "__main__":
    sys.exit(main())
