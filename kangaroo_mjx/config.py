"""Configuration: one config object per concern, the named presets, one override syntax.

A ``Setup`` holds the settings of one controlled robot and its task, a section each:

============  ==========================================  ===================================
section       class                                       defaults
============  ==========================================  ===================================
planner       ``planner_jax.PlannerConfig`` (its          ``controller.default_planner_config``
              ``solver``: ``qp_jax.SolverOptions``)       of the robot model
wbc           ``wbc_jax.WBCConfig`` (its ``solver``:      ``controller.default_wbc_config``
              ``qp_jax.SolverOptions``)                   of the robot model
controller    ``controller.ControllerConfig``             the class's
env           ``envs.push_recovery.PushRecoveryConfig``   the class's
rule          ``region_rule.RegionRuleConfig``            the class's
============  ==========================================  ===================================

Training adds its own sections (``ppo``, ``bank``, ``run``: ``training.train``).

**The default setup** (``defaults``, the preset ``default``) is the controller and task of the
default policy (``policy.DEFAULT_POLICY``, ``ppo-parametrised-lp0``), the one ``make train``
trains and every command line runs unless told otherwise: the ``capacity`` controller, the
``learn`` task and the paper's RL mode, which the preset ``learn_parametrised`` names (below).
The config classes' own defaults (``planner_jax.PlannerConfig()``,
``controller.ControllerConfig()``, ``envs.push_recovery.PushRecoveryConfig()``, with the
model's figures: ``paper_base``) are the paper's controller and task as the paper gives them;
every preset is a list of overrides of that base, so a preset names the same setup it named
before the default moved.

**Presets.** ``default``: the default setup (above), which is ``learn_parametrised``.
``paper``: the paper's RL mode (``env.controller_mode = "parametrised"``: the policy alone sets the
timing, the QP's timing term off, eta gating) on the paper's whole-body controller (no
leg-clearance rows, ``wbc.leg_clear_m = None``; the paper penalises self-collision instead),
with the paper's timing minima, region and task. ``capacity``: the paper's base with the
steps a policy may ask for widened to what the leg can do (docs/design.md, "Recovery
capacity"): phases down to 0.15 s (single) and 0.02 s (double support) and f up to 5 Hz for a
policy's faster cycle (``planner.T_ss_floor_s``, ``T_ds_floor_s``, ``f_max_hz``; the
baseline's nominal cycle keeps the paper's minima), the footstep and cross-over region
derived from the leg (``robot.step_region``), and a swing re-planned from the measured swing
foot (``controller.swing_replan``); the task is the paper's. ``learn``: ``capacity`` with the
task that PPO is to learn from (``envs.push_recovery``): the terminal DCM error observed and
rewarded as its residual at the preview's start (``env.dcm_error = "residual"``, clipped at
0.5 m, ``lam_dcm`` 10 per metre for centimetres), a leg contact that costs the penalty once
per touch and does not end the episode, the first push within one gait cycle (0.1-0.725 s) of
the reset, and a push curriculum per phase quarter and direction that holds each cell's
survival near 50 %, a fifth of the pushes kept in the paper's 200-400 N
(``env.push_curriculum``), and a critic that also sees the push, the timing and the base's
tilt (``env.privileged_critic``); the action is the paper's direct (f, r, theta), acting
through the step QP's timing (``env.controller_mode = "parametrised_qp"``).
``learn_parametrised``: ``learn`` in the paper's RL mode (``env.controller_mode =
"parametrised"``: the policy's f and r set the step timing alone, the QP's timing term off,
eta gating), the mode of the paper's policy and of the default one.
``learn_residual``: ``learn`` with the action a correction added to the capture-region
rule's (``env.action_mode = "rule_residual"``; the rule's settings are the ``rule``
section), so that PPO starts from the rule on the same controller (the setup of the earlier
default policy ``ppo-residual-res0``).

**Overrides** (``apply_overrides``, every command line's ``--set``): ``SECTION.KEY=VALUE``,
with ``SECTION.KEY.SUBKEY=VALUE`` for a nested config (``wbc.solver.max_iter=60``), the value
read as JSON where it parses (``0.02``, ``true``, ``null``, ``[256, 256]``) and as a string
otherwise, then checked by the config's own ``__post_init__``, whose error names the field.
This is Playground's ``update_from_flattened_dict``, for frozen configs.

``Setup.to_dict`` gives every field's value (JSON-able), so a policy folder or a run folder
records the full settings it was made with, and ``Setup.from_dict`` rebuilds them (a field
missing from the dict, e.g. one added to the code since, takes the class's default, which is
the behaviour from before the field existed, except where ``RECORDED_BEFORE`` gives the value
that runs the recording as it was made: solver polishing off).
"""

from __future__ import annotations

import dataclasses
import json
from typing import Any

import mujoco

from kangaroo_mjx import planner_jax, qp_jax, wbc_jax
from kangaroo_mjx.controller import (
    ControllerConfig,
    WalkingController,
    default_planner_config,
    default_wbc_config,
)
from kangaroo_mjx.envs.push_recovery import PushRecoveryConfig
from kangaroo_mjx.envs.walking_sim import SimConfig, WalkingSim
from kangaroo_mjx.region_rule import RegionRuleConfig
from kangaroo_mjx.robot import RobotInfo, load_model, step_region

SECTIONS = ("planner", "wbc", "controller", "env", "rule")


def capacity_overrides(info: RobotInfo) -> tuple[str, ...]:
    """The ``capacity`` preset (module docstring) for the robot ``info``."""
    region = step_region(info)
    return ("planner.T_ss_floor_s=0.15", "planner.T_ds_floor_s=0.02", "planner.f_max_hz=5.0",
            *(f"planner.{k}={v!r}" for k, v in region.items()), "controller.swing_replan=true")


# the task PPO learns from (issue of a policy that learns; docs/design.md, "The training task")
LEARN_ENV = ('env.dcm_error="residual"', "env.dcm_residual_clip_m=0.5", "env.lam_dcm=10.0",
             "env.colli_ends_episode=false", "env.first_push_min_s=0.1",
             "env.first_push_window_s=0.625", "env.push_curriculum=true",
             "env.privileged_critic=true")


def learn_overrides(info: RobotInfo) -> tuple[str, ...]:
    """The ``learn`` preset (module docstring): ``capacity`` and the training task's
    ``LEARN_ENV``."""
    return capacity_overrides(info) + LEARN_ENV


def learn_parametrised_overrides(info: RobotInfo) -> tuple[str, ...]:
    """The ``learn_parametrised`` preset (module docstring): ``learn`` in the paper's RL
    mode."""
    return learn_overrides(info) + ('env.controller_mode="parametrised"',)


def learn_residual_overrides(info: RobotInfo) -> tuple[str, ...]:
    """The ``learn_residual`` preset (module docstring): ``learn`` acting around the rule."""
    return learn_overrides(info) + ('env.action_mode="rule_residual"',)


# a preset's overrides, or a function of the robot's figures that gives them
PRESETS: dict[str, Any] = {
    "default": learn_parametrised_overrides,
    "paper": ("env.controller_mode=\"parametrised\"", "wbc.leg_clear_m=null"),
    "capacity": capacity_overrides,
    "learn": learn_overrides,
    "learn_parametrised": learn_parametrised_overrides,
    "learn_residual": learn_residual_overrides,
}
# nested config classes, by (section, field)
_NESTED = {("wbc", "solver"): qp_jax.SolverOptions, ("planner", "solver"): qp_jax.SolverOptions}
# fields added to a config after settings were first recorded, with the value that makes a
# recording that lacks them run as it was made (``Setup.from_dict``), where that is not the
# current default: solver polishing (``qp_jax.SolverOptions.polish``) came after the first
# policies and runs and is on in the WBC's solver now
RECORDED_BEFORE = {("wbc", "solver", "polish"): 0, ("planner", "solver", "polish"): 0}


@dataclasses.dataclass(frozen=True)
class Setup:
    """The settings of one controlled robot and its task (module docstring)."""

    planner: planner_jax.PlannerConfig
    wbc: wbc_jax.WBCConfig
    controller: ControllerConfig
    env: PushRecoveryConfig
    rule: RegionRuleConfig

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """{section: {field: value}}, every field, JSON-able."""
        return {sec: _as_dict(getattr(self, sec)) for sec in SECTIONS}

    @classmethod
    def from_dict(cls, d: dict, info: RobotInfo | None = None) -> Setup:
        """The setup of ``to_dict``'s output (sections or fields missing: defaults).

        Raises:
          ValueError: for an unknown section or field, or a value its config refuses.
        """
        unknown = set(d) - set(SECTIONS)
        if unknown:
            raise ValueError(f"unknown config sections {sorted(unknown)}; known: {SECTIONS}")
        base = paper_base(info)
        d = {sec: dict(v) for sec, v in d.items()}
        for (sec, field, sub), value in RECORDED_BEFORE.items():
            if isinstance(d.get(sec, {}).get(field), dict) and sub not in d[sec][field]:
                d[sec][field] = dict(d[sec][field], **{sub: value})
        return dataclasses.replace(base, **{
            sec: _with_fields(sec, getattr(base, sec), d[sec]) for sec in d})

    def controller_for(self, m: mujoco.MjModel) -> WalkingController:
        """The walking controller of these settings for the model ``m``."""
        return WalkingController(m, self.planner, self.wbc, self.controller)

    def sim(self, mode: str | None = None, m: mujoco.MjModel | None = None,
            **sim_kw) -> WalkingSim:
        """A ``WalkingSim`` of these settings.

        Args:
          mode: ``SimConfig.mode``; None = the env's ``controller_mode`` (the policy's).
          m: MuJoCo model (default: ``robot.load_model()``).
          **sim_kw: other ``SimConfig`` fields (e.g. ``max_pushes``); the push point is the
            env's (``env.push_point``) unless given.
        """
        m = m if m is not None else load_model()
        sim_kw = dict(dict(push_point=self.env.push_point), **sim_kw)
        return WalkingSim(m, self.controller_for(m),
                          SimConfig(mode=mode or self.env.controller_mode, **sim_kw))


def paper_base(info: RobotInfo | None = None) -> Setup:
    """The config classes' own defaults with the figures of the robot ``info`` (default: the
    Kangaroo model): the paper's controller and task, which every preset overrides (module
    docstring)."""
    info = info if info is not None else RobotInfo.from_model(load_model())
    planner = default_planner_config(info)
    return Setup(planner=planner,
                 wbc=default_wbc_config(info, com_height_m=planner.com_height_m),
                 controller=ControllerConfig(), env=PushRecoveryConfig(),
                 rule=RegionRuleConfig())


def resolve(preset: str = "default", overrides=(), info: RobotInfo | None = None) -> Setup:
    """The paper's base (``paper_base``), then the preset's overrides, then ``overrides``
    (``SECTION.KEY=VALUE``).

    Raises:
      ValueError: for an unknown preset, or a bad override (naming it).
    """
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {tuple(PRESETS)}, got {preset!r}")
    info = info if info is not None else RobotInfo.from_model(load_model())
    own = PRESETS[preset](info) if callable(PRESETS[preset]) else PRESETS[preset]
    return apply_overrides(paper_base(info), list(own) + list(overrides))


def defaults(info: RobotInfo | None = None) -> Setup:
    """The code's default setup for the robot ``info`` (default: the Kangaroo model): the
    preset ``default``, the default policy's controller and task (module docstring)."""
    return resolve("default", info=info)


def parse_override(text: str, sections) -> tuple[str, tuple[str, ...], Any]:
    """(section, key path, value) of ``SECTION.KEY[.SUBKEY]=VALUE`` (module docstring).

    Raises:
      ValueError: naming ``text`` where it is not of that form or the section is unknown.
    """
    key, sep, val = text.partition("=")
    path = tuple(key.strip().split("."))
    if not sep or len(path) < 2 or path[0] not in sections or not all(path):
        raise ValueError(f"--set {text!r}: expected SECTION.KEY=VALUE with SECTION one of "
                         f"{tuple(sections)}")
    try:
        value = json.loads(val)
    except json.JSONDecodeError:
        value = val
    return path[0], path[1:], value


def apply_overrides(setup: Setup, overrides) -> Setup:
    """``setup`` with the ``SECTION.KEY=VALUE`` overrides applied in order.

    Raises:
      ValueError: naming the override for an unknown section or key, a value of the wrong
        kind, or one its config refuses.
    """
    for text in overrides:
        sec, path, value = parse_override(text, SECTIONS)
        try:
            new = set_field(sec, getattr(setup, sec), path, value)
        except (TypeError, ValueError) as e:
            raise ValueError(f"--set {text!r}: {e}") from None
        setup = dataclasses.replace(setup, **{sec: new})
    return setup


def set_field(section: str, obj, path: tuple[str, ...], value):
    """``obj`` (a config dataclass of ``section``) with the field ``path`` set to ``value``.

    The value must be of the kind of the field's current one (a number for a number, a bool
    for a bool, a list for a tuple; None where the field may be None); the config's own checks
    then validate it.
    """
    names = {f.name for f in dataclasses.fields(obj)}
    name = path[0]
    if name not in names:
        raise ValueError(f"{section} has no field {name!r}; fields: {sorted(names)}")
    old = getattr(obj, name)
    if len(path) > 1:
        if (section, name) not in _NESTED:
            raise ValueError(f"{section}.{name} is not a nested config")
        return _replace(obj, **{name: set_field(f"{section}.{name}", old, path[1:], value)})
    return _replace(obj, **{name: _typed(f"{section}.{name}", old, value)})


def _typed(name: str, old, value):
    """``value`` converted to the kind of ``old`` (the field's current value)."""
    if value is None or old is None:
        return value
    if isinstance(old, bool) or isinstance(value, bool):
        if not (isinstance(old, bool) and isinstance(value, bool)):
            raise ValueError(f"{name} takes a value like {old!r}, got {value!r}")
        return value
    if isinstance(old, (int, float)):
        if not isinstance(value, (int, float)):
            raise ValueError(f"{name} takes a number, got {value!r}")
        return float(value) if isinstance(old, float) else value
    if isinstance(old, tuple):
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{name} takes a list, got {value!r}")
        return tuple(value)
    if isinstance(old, str) and not isinstance(value, str):
        raise ValueError(f"{name} takes a string, got {value!r}")
    return value


def _replace(obj, **kw):
    return obj.replace(**kw) if hasattr(obj, "replace") else dataclasses.replace(obj, **kw)


def _as_dict(obj) -> dict:
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        out[f.name] = (_as_dict(v) if dataclasses.is_dataclass(v)
                       else list(v) if isinstance(v, tuple) else v)
    return out


def _with_fields(section: str, obj, values: dict):
    """``obj`` with every field in ``values`` set (nested configs from their dicts)."""
    names = {f.name for f in dataclasses.fields(obj)}
    unknown = set(values) - names
    if unknown:
        raise ValueError(f"{section}: unknown fields {sorted(unknown)}")
    kw = {}
    for k, v in values.items():
        nested = _NESTED.get((section, k))
        if nested is not None:
            kw[k] = _with_fields(f"{section}.{k}", getattr(obj, k), v)
        else:
            kw[k] = tuple(v) if isinstance(v, list) else v
    return _replace(obj, **kw)
