"""DCM/VRP closed forms (paper section II and eq. forwardDCM): the coefficients of one phase,
the forward and backward waypoint recursions, the DS linearisation, the references of the next
sample and the DCM tracking law. Pure functions of arrays, jit/vmap-able.

``xi_dot = (xi - v) / b`` with ``b = sqrt(dz / g)``; over one phase of duration T with the VRP
linearly interpolated from ``v0`` to ``vT``, ``xi(t) = alpha(t) v0 + beta(t) vT + gamma(t) xi0``
(``phase_coefficients``). Every closed form here is tested against a numerical integration of
the ODE (scipy's ``solve_ivp``) in tests/test_planner_jax.py.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from kangaroo_mjx.validation import check_range


def phase_coefficients(t, T, b):
    """Forward DCM coefficients over one phase with a linearly interpolated VRP.

    ``xi(t) = alpha v0 + beta vT + gamma xi0`` solves ``xi_dot = (xi - v) / b`` with
    ``v(t) = v0 + (vT - v0) t / T`` from ``xi(0) = xi0``::

        alpha = 1 - t/T - b/T - e^{t/b} (1 - b/T)
        beta  = t/T + b/T - e^{t/b} b/T
        gamma = e^{t/b}                      (alpha + beta + gamma = 1)

    At ``t = T`` these are the paper's ``alpha_T, beta_T, gamma_T``.

    Args:
      t: [...] time in the phase [s].
      T: [...] phase duration [s] (> 0).
      b: [...] time constant sqrt(dz / g) [s] (> 0).

    Returns:
      (alpha, beta, gamma), each broadcast to the inputs' shape.
    """
    check_range("T", T, 0.0, math.inf, lo_open=True, unit="s")
    check_range("b", b, 0.0, math.inf, lo_open=True, unit="s")
    e = jnp.exp(t / b)
    alpha = 1.0 - t / T - b / T - e * (1.0 - b / T)
    beta = t / T + b / T - e * b / T
    return alpha, beta, e


def backward_coefficients(T, b):
    """Backward DCM coefficients: ``xi0 = a v0 + c vT + e xiT`` over a phase of duration T.

    ``a = 1 - b/T + (b/T) e^{-T/b}``, ``c = b/T - (1 + b/T) e^{-T/b}``, ``e = e^{-T/b}``; all are
    non-negative and sum to one.

    Args:
      T: [...] phase duration [s] (> 0).
      b: [...] time constant [s] (> 0).

    Returns:
      (a, c, e).
    """
    check_range("T", T, 0.0, math.inf, lo_open=True, unit="s")
    q = jnp.exp(-T / b)
    return 1.0 - b / T + (b / T) * q, b / T - (1.0 + b / T) * q, q


def forward_recursion(v_W, T_s, xi1_W, b):
    """Forward DCM waypoint recursion (paper eq. forwardDCM).

    Args:
      v_W: [N + 1, D] VRP waypoints [m].
      T_s: [N] phase durations [s].
      xi1_W: [D] DCM at the start of the first phase [m].
      b: time constant [s].

    Returns:
      [N + 1, D] DCM waypoints, the first being ``xi1_W``.
    """
    a, be, c = phase_coefficients(T_s, T_s, b)

    def step(xi, inp):
        ai, bi, ci, v0, vT = inp
        xn = ai * v0 + bi * vT + ci * xi
        return xn, xn

    _, xs = jax.lax.scan(step, xi1_W, (a, be, c, v_W[:-1], v_W[1:]))
    return jnp.concatenate([xi1_W[None], xs], 0)


def backward_recursion(v_W, T_s, xi_end_W, b):
    """Backward DCM waypoint recursion from a terminal DCM (paper section II-A).

    Args:
      v_W: [N + 1, D] VRP waypoints [m].
      T_s: [N] phase durations [s].
      xi_end_W: [D] terminal DCM [m].
      b: time constant [s].

    Returns:
      [N + 1, D] DCM waypoints, the last being ``xi_end_W``.
    """
    a, c, e = backward_coefficients(T_s, b)

    def step(xi, inp):
        ai, ci, ei, v0, vT = inp
        xp = ai * v0 + ci * vT + ei * xi
        return xp, xp

    _, xs = jax.lax.scan(step, xi_end_W, (a, c, e, v_W[:-1], v_W[1:]), reverse=True)
    return jnp.concatenate([xs, xi_end_W[None]], 0)


def recursion_weights(T_s, b):
    """Scalar weights of the forward recursion: ``xi_end = phi xi_start + psi @ v``.

    Args:
      T_s: [N] phase durations [s].
      b: time constant [s].

    Returns:
      (phi [], psi [N + 1]).
    """
    a, be, c = phase_coefficients(T_s, T_s, b)
    n = T_s.shape[0]

    def step(carry, inp):
        phi, psi = carry
        i, ai, bi, ci = inp
        psi = ci * psi
        psi = psi.at[i].add(ai)
        psi = psi.at[i + 1].add(bi)
        return (ci * phi, psi), None

    init = (jnp.ones((), T_s.dtype), jnp.zeros((n + 1,), T_s.dtype))
    (phi, psi), _ = jax.lax.scan(step, init, (jnp.arange(n), a, be, c))
    return phi, psi


def ds_coefficients_linear(T_lin, b):
    """First-order Taylor expansion of the DS coefficients about ``T_lin``.

    ``alpha(T) ~ alpha_c + alpha_l (T - T_lin)`` and likewise for beta and gamma, where
    ``gamma = e^{T/b}``, ``beta = b/T + 1 - gamma b/T``, ``alpha = 1 - beta - gamma``::

        gamma_c = e^{T_lin/b},   gamma_l = gamma_c / b
        beta_c  = b/T_lin + 1 - gamma_c b/T_lin
        beta_l  = -b/T_lin^2 + gamma_c b/T_lin^2 - gamma_l b/T_lin
        alpha_c = 1 - beta_c - gamma_c,   alpha_l = -beta_l - gamma_l

    Args:
      T_lin: [...] linearisation point [s] (> 0).
      b: time constant [s].

    Returns:
      ((alpha_c, beta_c, gamma_c), (alpha_l, beta_l, gamma_l)).
    """
    gc = jnp.exp(T_lin / b)
    gl = gc / b
    bc = b / T_lin + 1.0 - gc * b / T_lin
    bl = -b / T_lin**2 + gc * b / T_lin**2 - gl * b / T_lin
    return (1.0 - bc - gc, bc, gc), (-bl - gl, bl, gl)


def dcm_tracking_vrp(xi_meas_W, xi_ref_W, v_ref_W, b, K_xi):
    """DCM tracking law (paper eq. DCMcontroller): ``v = v_ref + (1 + b K_xi)(xi - xi_ref)``.

    Args:
      xi_meas_W: [..., D] measured DCM [m].
      xi_ref_W: [..., D] reference DCM [m].
      v_ref_W: [..., D] reference VRP [m].
      b: time constant [s].
      K_xi: scalar or [D] diagonal gain [1/s] (> 0 for stable tracking).

    Returns:
      [..., D] commanded VRP [m].
    """
    return v_ref_W + (1.0 + b * jnp.asarray(K_xi)) * (xi_meas_W - xi_ref_W)


def step_time_from_gamma(gamma, b):
    """Step time of the exact single-support timing: ``T* = b ln(gamma)`` (section III-B.2).

    Args:
      gamma: [...] the QP's ``gamma = exp(T / b)`` (values below 1 + 1e-12 are raised to it).
      b: time constant [s].

    Returns:
      [...] T* [s].
    """
    return b * jnp.log(jnp.maximum(gamma, 1.0 + 1e-12))


def next_sample_references(v1_W, v2_W, xi1_W, T_rem_s, t_s, b):
    """VRP and DCM references ``t_s`` into the current phase (paper eqs. currVRP and xiref):

    ``v(t_s) = (1 - t_s / T_rem) v_1 + (t_s / T_rem) v_2`` and
    ``xi(t_s) = alpha(t_s) v_1 + beta(t_s) v_2 + gamma(t_s) xi_1`` with the coefficients of
    ``phase_coefficients(t_s, T_rem, b)``.

    Args:
      v1_W, v2_W: [D] the phase's VRP start and end waypoints [m].
      xi1_W: [D] DCM start of the phase [m].
      T_rem_s: [] phase (remaining) duration [s].
      t_s: [] sample time [s].
      b: time constant [s].

    Returns:
      (v_ref_W [D], xi_ref_W [D]) [m].
    """
    v_next = (1.0 - t_s / T_rem_s) * v1_W + (t_s / T_rem_s) * v2_W
    al, be, ga = phase_coefficients(t_s, T_rem_s, b)
    return v_next, al * v1_W + be * v2_W + ga * xi1_W
