"""Swing-foot trajectory of the walking controller: from the lift-off point to the planned
footstep over the planned single support.

Horizontal: the rest-to-rest quintic ``h(s) = 10 s^3 - 15 s^4 + 6 s^5`` of ``s = t / T`` (zero
velocity and acceleration at both ends); vertical: ``apex * 16 s^2 (1 - s)^2`` (the apex at
``s = 1/2``, zero height and vertical velocity at both ends). The controller evaluates it every
tick with the planner's current footstep and swing time ``T = t_phase + T_rem``, so it follows
the plan as the step QP moves the footstep or shortens the step.
"""

from __future__ import annotations

import jax.numpy as jnp

QUINTIC_PEAK_SPEED = 1.875  # peak speed of a rest-to-rest quintic over distance d and time T: d/T


def quintic(s, T_s):
    """The rest-to-rest quintic ``h(s) = 10 s^3 - 15 s^4 + 6 s^5`` and its first two time
    derivatives for ``s = t / T`` (``s`` clipped to [0, 1] by the caller).

    Returns:
      (h, dh/dt [1/s], d2h/dt2 [1/s^2]).
    """
    h = 10 * s**3 - 15 * s**4 + 6 * s**5
    dh = (30 * s**2 - 60 * s**3 + 30 * s**4) / T_s
    ddh = (60 * s - 180 * s**2 + 120 * s**3) / T_s**2
    return h, dh, ddh


def apex_profile(s, T_s, apex_m):
    """Swing height ``apex * 16 s^2 (1 - s)^2`` and its first two time derivatives.

    Returns:
      (z [m], dz/dt [m/s], d2z/dt2 [m/s^2]).
    """
    z = apex_m * 16 * s**2 * (1 - s) ** 2
    dz = apex_m * 16 * (2 * s * (1 - s) ** 2 - 2 * s**2 * (1 - s)) / T_s
    ddz = apex_m * 16 * (2 * (1 - s) ** 2 - 8 * s * (1 - s) + 2 * s**2) / T_s**2
    return z, dz, ddz


def swing_reference(p0_W, p1_W, t_s, T_s, apex_m):
    """Swing sole position, velocity and acceleration from p0 to p1 over T (module docstring).

    ``T`` is treated as fixed within the tick.

    Args:
      p0_W, p1_W: [2] lift-off and target sole positions (horizontal) [m].
      t_s: [] time since lift-off [s].
      T_s: [] swing duration [s] (> 0).
      apex_m: apex height above the floor [m].

    Returns:
      (p_W [3] [m], v_W [3] [m/s], a_W [3] [m/s^2]).
    """
    s = jnp.clip(t_s / T_s, 0.0, 1.0)
    h, dh, ddh = quintic(s, T_s)
    z, dz, ddz = apex_profile(s, T_s, apex_m)
    dp = p1_W - p0_W
    return (jnp.concatenate([p0_W + dp * h, z[None]]), jnp.concatenate([dp * dh, dz[None]]),
            jnp.concatenate([dp * ddh, ddz[None]]))
