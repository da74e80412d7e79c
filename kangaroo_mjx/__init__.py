"""kangaroo_mjx: RL-enhanced model-based push recovery for the Kangaroo humanoid in JAX/MJX.

Public API (the JAX planner library):

- ``kangaroo_mjx.planner_jax``: DCM/VRP closed forms (``phase_coefficients``), nominal gait,
  ankle/step split, the step-and-timing QP and one planner tick (``plan_tick``).
- ``kangaroo_mjx.qp_jax``: the batched interior-point QP solver (``solve_box_qp``,
  ``solve_qp``).
- ``kangaroo_mjx.frames``: frame, unit and push-direction conventions.
- ``kangaroo_mjx.robot``: the Kangaroo model, its figures (``RobotInfo``) and its dynamics
  quantities (imports MuJoCo and MJX; not imported here).
- ``kangaroo_mjx.wbc_jax``: the whole-body controller; ``kangaroo_mjx.controller``: the walking
  controller and the configs built from the model (both import ``robot``; not imported here).
- ``kangaroo_mjx.envs``: the controlled robot simulated in MJX; ``kangaroo_mjx.evaluation``:
  figures of merit; ``kangaroo_mjx.viz``: figures and videos; ``kangaroo_mjx.training``: the
  pieces Brax's training needs (not imported here).

Importing the package imports JAX but not MuJoCo, so the planner runs wherever JAX does.
"""

from kangaroo_mjx import frames, planner_jax, qp_jax
from kangaroo_mjx.planner_jax import (
    PlannerConfig,
    PlannerState,
    PlanRefs,
    dcm_tracking_vrp,
    init_state,
    phase_coefficients,
    plan_tick,
)
from kangaroo_mjx.qp_jax import QPResult, solve_box_qp, solve_qp

__all__ = [
    "frames", "planner_jax", "qp_jax", "PlannerConfig", "PlannerState", "PlanRefs",
    "dcm_tracking_vrp", "init_state", "phase_coefficients", "plan_tick", "QPResult",
    "solve_box_qp", "solve_qp",
]
__version__ = "0.1.0"
