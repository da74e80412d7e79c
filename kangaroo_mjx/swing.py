"""Swing-foot trajectory of the walking controller: from the lift-off point to the planned
footstep over the planned single support.

Horizontal: the rest-to-rest quintic ``h(s) = 10 s^3 - 15 s^4 + 6 s^5`` of ``s = t / T`` (zero
velocity and acceleration at both ends); vertical: ``apex * 16 s^2 (1 - s)^2`` (the apex at
``s = 1/2``, zero height and vertical velocity at both ends). The controller evaluates it every
tick with the planner's current footstep and swing time ``T = t_phase + T_rem``, so it follows
the plan as the step QP moves the footstep or shortens the step (``swing_reference``).

Re-planned (``swing_replan``, ``ControllerConfig.swing_replan``): every tick the horizontal
reference is planned again from the swing foot's *measured* position and velocity and the last
reference's acceleration, a quintic to the footstep at rest over the remaining time, so a
target that moves or a step that is shortened late changes the reference continuously instead
of making it jump; its acceleration is capped at what the leg can give (``a_max``), so the
reference never asks more than that: a step shortened beyond it lands late, where the
lift-off based reference would ask for an acceleration the WBC cannot produce.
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


def swing_replan(p_W, v_W, a_prev_W, p1_W, T_s, dt_s, a_max_mps2):
    """One tick of the re-planned horizontal swing reference (module docstring).

    The quintic ``x(s)``, ``s = t / T``, with ``x(0) = p``, ``x'(0) = v``, ``x''(0) = a_prev``
    and ``x(1) = p1``, ``x'(1) = x''(1) = 0``, evaluated ``dt_s`` ahead; the acceleration it
    gives there is capped at ``a_max_mps2`` in norm, and the position and velocity follow from
    the capped acceleration over ``dt_s``.

    Args:
      p_W, v_W: [2] measured swing sole position [m] and velocity [m/s].
      a_prev_W: [2] the last tick's reference acceleration [m/s^2].
      p1_W: [2] the target (the planned footstep) [m].
      T_s: [] remaining swing time [s]; taken as at least ``dt_s``.
      dt_s: the tick [s].
      a_max_mps2: the acceleration cap [m/s^2].

    Returns:
      (p_W [2], v_W [2], a_W [2]) the reference ``dt_s`` ahead.
    """
    T = jnp.maximum(T_s, dt_s)
    d = p1_W - p_W
    V, Acc = v_W * T, a_prev_W * T**2
    c3 = (20.0 * d - 12.0 * V - 3.0 * Acc) / 2.0
    c4 = (-30.0 * d + 16.0 * V + 3.0 * Acc) / 2.0
    c5 = (12.0 * d - 6.0 * V - Acc) / 2.0
    s = jnp.asarray(dt_s, d.dtype) / T
    a = (Acc + 6.0 * c3 * s + 12.0 * c4 * s**2 + 20.0 * c5 * s**3) / T**2
    norm = jnp.sqrt(a @ a + jnp.finfo(a.dtype).tiny)
    a = a * jnp.minimum(1.0, a_max_mps2 / norm)
    v = v_W + a * dt_s
    return p_W + v_W * dt_s + 0.5 * a * dt_s**2, v, a
