"""Command line: batched push trials, the measurement the baseline and the RL policy are judged by.

Usage::

    python -m kangaroo_mjx.evaluate --mode {baseline,rl} [--policy DIR|rule]
        [--engine {mjx,mujoco}] --trials FILE.csv [--vref 0.3] [--batch N]
        [--start {rest,branch}] [--setup PRESET] [--set SECTION.KEY=VALUE ...]
        [--json]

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
``assets/policies/ppo-parametrised-lp0``) through ``policy.PolicyDriver`` and its own
controller settings (``Policy.setup``); ``--mode baseline`` the model-based step timing with
theta = 0 on the controller of ``--setup`` (``config.PRESETS``, default ``default``). ``--set
SECTION.KEY=VALUE`` (``config.apply_overrides``) changes a setting of that controller, or of the
policy's with ``--mode rl`` (the policy then acts through a controller it was not trained on).
``--mode rl --policy rule`` runs the capture-region rule (``region_rule.CaptureRegionRule``,
the base of ``ppo-residual-res0``) instead of a folder, on the controller of ``--setup`` and
``--set``: the rule on the same controller as a policy trained there. For the rule the
``default`` setup is ``learn`` (``RULE_DEFAULT_SETUP``: the default's controller and task with
the step QP's timing, since in the default's paper mode the rule's nominal f and r cannot walk
this robot from rest).

stdout (with ``--json``) is one JSON object: ``mode``, ``engine``, ``start``, ``policy`` (the
folder, ``rule:capture-region``, or null), ``setup`` (the preset of the baseline's or the rule's
controller; null for a policy folder), ``overrides``, ``vref_mps``, ``device``, ``wall_s``,
``trials`` (per row, in the file's order: ``force_N``, ``direction_deg``, ``onset_s``, ``quarter``
(``DS1``, ``DS2``, ``SS1`` or ``SS2``: the half of the double or single support the onset falls in,
from the phase's start and its nominal duration), ``recovered``, ``fell``, ``fall_time_s``,
``self_collision``, ``recovery_time_s``) and ``summary`` (``n``, ``recovered``, ``fell``,
``self_collision``, and the same counts per quarter). ``fell`` and ``self_collision`` count only up
to the end of the row's window; ``recovered`` means what it means in ``simulate`` (no fall and the
step part of the DCM error settled within the window). Without ``--json`` a short table is printed.
A bad file is a usage error that names the row and the column.
"""

from __future__ import annotations

import argparse
import logging
import math
import pathlib
import sys
import time

import jax

from kangaroo_mjx import config as config_lib
from kangaroo_mjx.evaluation.trials import (  # noqa: F401  (the evaluator's API, re-exported)
    BRANCH_EVERY_S,
    COLUMNS,
    QUARTERS,
    STARTS,
    TRIAL_KEYS,
    TrialFileError,
    branch_from,
    quarter_at,
    read_trials,
    record_walk,
    run_trials,
    summary,
    trial_result,
)
from kangaroo_mjx.policy import DEFAULT_POLICY, Policy
from kangaroo_mjx.region_rule import CaptureRegionRule
from kangaroo_mjx.results_io import json_text


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m kangaroo_mjx.evaluate",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("--mode", choices=("baseline", "rl"), required=True)
    p.add_argument("--policy", type=pathlib.Path, default=None,
                   help="policy folder, or 'rule' for the capture-region rule on --setup's "
                        "controller (--mode rl; default: "
                        "assets/policies/ppo-parametrised-lp0)")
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
    p.add_argument("--setup", default="default", choices=tuple(config_lib.PRESETS),
                   help="the controller settings of the baseline and of --policy rule "
                        "(config.PRESETS; for the rule, default means learn)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override one setting of the controller (repeatable)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


# the preset the capture-region rule runs on when the default is asked for: the default setup
# is the paper's mode, where the rule's nominal f and r would set the nominal timing, with
# which this robot does not get from rest to walking (lab/README.md, "The paper's mode walking
# from rest"); ``learn`` is the same controller and task with the step QP's timing
RULE_DEFAULT_SETUP = "learn"


def load_policy(policy: pathlib.Path | None, setup: str = "default", overrides=()):
    """What ``--mode rl`` runs: the policy folder ``policy`` (None: ``DEFAULT_POLICY``) on its
    own controller with ``overrides`` applied, or (``policy`` = ``rule``) the capture-region
    rule on the controller of the preset ``setup`` (``default``: ``RULE_DEFAULT_SETUP``) and
    ``overrides``. The rule sets theta itself (``env.action_mode = "direct"``); on a setup
    whose action is a correction of the rule's (``rule_residual``), it acts as that setup with
    no correction.

    Raises:
      FileNotFoundError, ValueError: for a folder that is not a policy, an unknown preset or
        a bad override (naming it).
    """
    if str(policy) == "rule":
        su = config_lib.resolve(RULE_DEFAULT_SETUP if setup == "default" else setup, overrides)
        if su.env.action_mode == "rule_residual":
            su = config_lib.apply_overrides(su, ['env.action_mode="direct"'])
        return CaptureRegionRule(su)
    pol = Policy.load(policy or DEFAULT_POLICY)
    return pol.with_setup(config_lib.apply_overrides(pol.setup, overrides)) if overrides else pol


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
    if a.mode == "rl" and a.setup != "default" and str(a.policy) != "rule":
        parser.error("--setup applies to --mode baseline and --policy rule; a policy folder "
                     "brings its own controller (change one setting with --set)")
    pol = setup = None
    try:
        if a.mode == "rl":
            pol = load_policy(a.policy, a.setup, a.set)
        else:
            setup = config_lib.resolve(a.setup, a.set)
    except (FileNotFoundError, ValueError) as e:
        parser.error(str(e))
    t0 = time.perf_counter()
    trials = run_trials(rows, mode=a.mode, policy=pol, engine=a.engine, vref_mps=a.vref,
                        batch=a.batch, start=a.start, setup=setup)
    res = dict(mode=a.mode, engine=a.engine, start=a.start,
               policy=str(pol.path) if pol else None,
               setup=a.setup if (pol is None or str(a.policy) == "rule") else None,
               overrides=a.set,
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
