"""The names of the push-recovery observation's entries, in their order (a module of its own:
the environment, the capture-region rule it can act around and the policy files all read it).

``OBS_NAMES``: the actor's 25 inputs (``envs.push_recovery``'s module docstring gives their
frames and units). ``RULE_OBS_NAMES``: what follows them where the action is a residual around
the capture-region rule (``PushRecoveryConfig.action_mode = "rule_residual"``): the rule's
region angle as an action component, ``theta_rule / theta_max`` in [-1, 1].
``PRIVILEGED_NAMES``: what the critic sees besides (``privileged_critic``).
"""

OBS_NAMES = (
    "swing_left", "in_ss", "xi_err_x_H", "xi_err_y_H", "xi_step_x_H", "xi_step_y_H", "T_rem_s",
    "footstep_x_H", "footstep_y_H", "swing_x_H", "swing_y_H", "com_x_H", "com_y_H", "com_z",
    "v_base_x_H", "v_base_y_H", "v_base_z", "w_base_x_B", "w_base_y_B", "w_base_z_B",
    "xi_end_err_x_H", "xi_end_err_y_H", "prev_f", "prev_r", "prev_theta")
RULE_OBS_NAMES = ("rule_theta",)
# heading frame ``_H``, base frame ``_B``
PRIVILEGED_NAMES = (
    "push_x_H_N", "push_y_H_N", "t_since_push_s", "impulse_left_Ns", "t_to_next_push_s",
    "footstep_adapt_x_H", "footstep_adapt_y_H", "eta", "qp_ok", "gravity_x_B", "gravity_y_B",
    "gravity_z_B", "base_z")
ACTION_MODES = ("direct", "rule_residual")


def obs_names(action_mode: str = "direct") -> tuple[str, ...]:
    """The actor's input names for an ``action_mode`` (``ACTION_MODES``).

    Raises:
      ValueError: for an unknown mode.
    """
    if action_mode not in ACTION_MODES:
        raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
    return OBS_NAMES + (RULE_OBS_NAMES if action_mode == "rule_residual" else ())
