"""Normalised one-degree-of-freedom JKR excursions: detached or captured, residual velocity.

State: the overlap ``x = delta_bar`` (positive = indentation) and its rate ``v``, in the
units of :mod:`katimage.simulate.jkr_force` (mass 1, force ``3 pi Gamma R``, energy
``U_bar``). Equation of motion::

    x'' = -P(x) - alpha (u / sqrt 2) x' - g_bar

with ``P`` the stable-branch JKR force, ``alpha`` the damping coefficient of
:func:`katimage.simulate.damping.damping_coefficient` (``sqrt(k_n) = u / sqrt 2``) and
``g_bar = m g / (3 pi Gamma R)`` an optional outward body force (gravity, the sphere
hanging under the substrate). Energy ``E = x'^2 / 2 + U_I(x) + g_bar x``.

Starts
------
``"C"`` (the KAT): the substrate stops as a step; the sphere, at its equilibrium overlap
(point C, or the equilibrium under ``g_bar``), keeps moving outward at ``v0``.
``"O"`` (an approach from far away): contact forms at ``x = 0`` moving inward at ``v0``;
the contact radius jumps to that of point O, the force to ``-4/9 = 8/9`` of the pull-off
force, and the internal energy to ``U_I(O)`` (the snap-on energy is lost).

Decision
--------
The contact breaks when the overlap falls below that of the break point (D, E or O). The
excursion is decided at the **first outward turning point**: if the overlap went below the
break overlap before the velocity turned inward, the sphere is *detached* (residual
velocity = speed at the break); otherwise it is *captured* (with non-negative damping,
later excursions reach no further). With the fixed-step integrator the minimum of the
cubic Hermite interpolant of each step is tested as well as the step ends, so shallow
excursions below the break point inside one step are not missed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import integrate, optimize

from katimage.errors import InputError
from katimage.physics.jkr import special_point
from katimage.simulate.jkr_force import (
    damping_stiffness_bar,
    equilibrium_delta_bar,
    contact_time_bar,
    hertz_contact_time_bar,
    jkr_energy_bar,
    jkr_force_bar,
    stable_u,
)

__all__ = ["Excursion", "excursion", "critical_speed_bar", "METHODS", "STARTS"]

METHODS = ("verlet", "adaptive")
STARTS = ("C", "O")
BREAK_POINTS = ("D", "E", "O")
#: give up (RuntimeError) after this many contact times T_C without a decision
_T_MAX_TC = 50.0


@dataclass(frozen=True)
class Excursion:
    """Outcome of one batch of normalised excursions (all arrays have shape (N,)).

    Attributes
    ----------
    detached : (N,) bool ndarray
        The overlap went below the break point before the first outward turning point.
    v_res_bar : (N,) ndarray
        Speed at the break (detached), 0 for captured spheres.
    x_min_bar : (N,) ndarray
        Smallest overlap reached (step ends / event state).
    t_bar : (N,) ndarray
        Time of the decision.
    energy_start_bar, energy_end_bar : (N,) ndarray
        ``E`` at the start and at the decision (equal when undamped, up to the
        integration error).
    energy_drift_bar : (N,) ndarray
        Largest ``|E(t) - E(0)|`` over the steps (fixed step) or at the decision (adaptive):
        the integration error when undamped; includes the dissipation when damped.
    n_steps : (N,) int ndarray
        Steps taken.
    """

    detached: np.ndarray
    v_res_bar: np.ndarray
    x_min_bar: np.ndarray
    t_bar: np.ndarray
    energy_start_bar: np.ndarray
    energy_end_bar: np.ndarray
    energy_drift_bar: np.ndarray
    n_steps: np.ndarray


def _check(break_at, method, start, alpha, g_bar):
    if break_at not in BREAK_POINTS:
        raise InputError(f"break_at = {break_at!r}: choose D (JKR, EDEM V2), E (LAMMPS) or O (delta = 0)")
    if method not in METHODS:
        raise InputError(f"method = {method!r}: choose 'verlet' (fixed step) or 'adaptive' (DOP853 reference)")
    if start not in STARTS:
        raise InputError(f"start = {start!r}: choose 'C' (KAT step) or 'O' (approach, contact forms at delta = 0)")
    if not (alpha >= 0 and math.isfinite(alpha)):
        raise InputError(f"damping coefficient alpha = {alpha!r} must be finite and >= 0")
    if not (0 <= g_bar < 0.5):
        raise InputError(f"g_bar = {g_bar!r} must be in [0, 1/2): gravity beyond the pull-off force")


def _energy(x, v, g_bar):
    return 0.5 * v * v + jkr_energy_bar(stable_u(x)) + g_bar * x


def _initial(v0, start, g_bar):
    v0 = np.atleast_1d(np.asarray(v0, dtype=np.float64))
    if np.any(~np.isfinite(v0)) or np.any(v0 <= 0):
        raise InputError("initial speeds v0_bar must be finite and > 0")
    if start == "C":
        x0 = np.full_like(v0, equilibrium_delta_bar(g_bar))
        return x0, -v0  # outward: the overlap decreases
    return np.zeros_like(v0), v0.copy()  # inward at contact formation


def _hermite_min(x0, v0, x1, v1, dt):
    """Minimum over the step of the cubic Hermite interpolant through (x, v) at both ends."""
    m0, m1 = dt * v0, dt * v1
    a = 6.0 * x0 + 3.0 * m0 - 6.0 * x1 + 3.0 * m1
    b = -6.0 * x0 - 4.0 * m0 + 6.0 * x1 - 2.0 * m1
    c = m0
    best = np.minimum(x0, x1)
    disc = b * b - 4.0 * a * c
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        lin = np.where(b != 0, -c / b, -1.0)
        r1 = np.where(a != 0, (-b - sq) / (2.0 * a), lin)
        r2 = np.where(a != 0, (-b + sq) / (2.0 * a), lin)
    for s in (r1, r2):
        inside = ok & (s > 0) & (s < 1)
        s = np.where(inside, s, 0.0)
        h00 = 2 * s**3 - 3 * s**2 + 1
        h10 = s**3 - 2 * s**2 + s
        h01 = -2 * s**3 + 3 * s**2
        h11 = s**3 - s**2
        p = h00 * x0 + h10 * m0 + h01 * x1 + h11 * m1
        best = np.where(inside, np.minimum(best, p), best)
    return best


def _verlet(x, v, x_break, u_break_energy, alpha, g_bar, dt):
    n = x.size
    detached = np.zeros(n, bool)
    decided = np.zeros(n, bool)
    v_res = np.zeros(n)
    x_min = x.copy()
    t = np.zeros(n)
    steps = np.zeros(n, int)
    e0 = _energy(x, v, g_bar)
    e_end = e0.copy()
    drift = np.zeros(n)
    p, u = jkr_force_bar(x)
    acc = -p - alpha * np.sqrt(damping_stiffness_bar(u)) * v - g_bar
    max_steps = int(np.ceil(_T_MAX_TC * contact_time_bar() / dt.min()))
    idx = np.arange(n)
    for _ in range(max_steps):
        if idx.size == 0:
            break
        xi, vi, ai, h = x[idx], v[idx], acc[idx], dt[idx]
        v_half = vi + 0.5 * h * ai
        x_new = xi + h * v_half
        p, u = jkr_force_bar(x_new)
        c = alpha * np.sqrt(damping_stiffness_bar(u))
        v_new = (v_half - 0.5 * h * (p + g_bar)) / (1.0 + 0.5 * h * c)
        a_new = -p - c * v_new - g_bar
        crossed = (x_new < x_break) | (_hermite_min(xi, vi, x_new, v_new, h) < x_break)
        turned = (vi < 0) & (v_new >= 0)
        done = crossed | turned
        # before the break: energy at the step end (the last state in contact otherwise)
        e_new = np.where(crossed, _energy(xi, vi, g_bar), _energy(x_new, v_new, g_bar))
        drift[idx] = np.maximum(drift[idx], np.abs(e_new - e0[idx]))
        x_min[idx] = np.minimum(x_min[idx], np.where(crossed, xi, x_new))
        t[idx] += h
        steps[idx] += 1
        x[idx], v[idx], acc[idx] = x_new, v_new, a_new
        if np.any(done):
            j = idx[done]
            detached[j] = crossed[done]
            e_end[j] = e_new[done]
            # residual kinetic energy from the last state in contact (damping of the last
            # partial step neglected: O(dt) of a term already O(alpha))
            ke = e_new[done] - u_break_energy - g_bar * x_break
            v_res[j] = np.where(crossed[done], np.sqrt(2.0 * np.maximum(ke, 0.0)), 0.0)
            decided[j] = True
            idx = idx[~done]
    if idx.size:
        raise RuntimeError(f"{idx.size} excursion(s) undecided after {max_steps} steps (dt = {dt.min():.3g})")
    return Excursion(detached, v_res, x_min, t, e0, e_end, drift, steps)


def _adaptive(x, v, x_break, alpha, g_bar, rtol, atol):
    n = x.size
    out = {k: np.zeros(n) for k in ("v_res", "x_min", "t", "e0", "e1", "drift")}
    detached = np.zeros(n, bool)
    steps = np.zeros(n, int)
    t_max = _T_MAX_TC * contact_time_bar()

    def rhs(t, y):
        p, u = jkr_force_bar(y[0])
        return (y[1], -p - alpha * math.sqrt(damping_stiffness_bar(u)) * y[1] - g_bar)

    def broke(t, y):
        return y[0] - x_break

    broke.terminal, broke.direction = True, -1

    def turned(t, y):
        return y[1]

    turned.terminal, turned.direction = True, 1
    for i in range(n):
        sol = integrate.solve_ivp(
            rhs, (0.0, t_max), (x[i], v[i]), method="DOP853", rtol=rtol, atol=atol, events=(broke, turned),
            dense_output=True,
        )
        if sol.t_events[0].size:
            detached[i], (xe, ve), te = True, sol.y_events[0][0], sol.t_events[0][0]
        elif sol.t_events[1].size:
            (xe, ve), te = sol.y_events[1][0], sol.t_events[1][0]
            if xe < x_break:
                # the whole excursion below the break point fell inside one step (no sign
                # change of x - x_break at step ends): cross it on the dense output
                t_prev = sol.t[-2] if sol.t.size > 1 else 0.0
                te = optimize.brentq(lambda s: sol.sol(s)[0] - x_break, t_prev, te, xtol=1e-15, rtol=4 * np.finfo(float).eps)
                detached[i], (xe, ve) = True, sol.sol(te)
        else:
            raise RuntimeError(f"excursion {i} undecided after t = {t_max:.3g} (status {sol.status}: {sol.message})")
        e0, e1 = float(_energy(x[i], v[i], g_bar)), float(_energy(xe, ve, g_bar))
        out["v_res"][i] = abs(ve) if detached[i] else 0.0
        out["x_min"][i] = min(sol.y[0].min(), xe)
        out["t"][i], out["e0"][i], out["e1"][i], out["drift"][i] = te, e0, e1, abs(e1 - e0)
        steps[i] = sol.t.size - 1
    return Excursion(detached, out["v_res"], out["x_min"], out["t"], out["e0"], out["e1"], out["drift"], steps)


def excursion(
    v0_bar,
    *,
    break_at: str = "D",
    alpha: float = 0.0,
    g_bar: float = 0.0,
    start: str = "C",
    method: str = "verlet",
    dt_bar: float | None = None,
    steps_per_period: int = 200,
    rtol: float = 1e-12,
    atol: float = 1e-14,
) -> Excursion:
    """Integrate normalised JKR excursions until each one is decided.

    Parameters
    ----------
    v0_bar : float or (N,) ndarray
        Initial speed(s) ``> 0`` (kinetic energy ``v0^2 / 2`` in units of U_bar).
    break_at : {"D", "E", "O"}, optional
        Where the contact breaks (JKR/EDEM V2, LAMMPS, wall models).
    alpha : float, optional
        Damping coefficient (0 = undamped), from the restitution coefficient by
        :func:`katimage.simulate.damping.damping_coefficient`.
    g_bar : float, optional
        Outward body force ``m g / (3 pi Gamma R)`` (0 = no gravity).
    start : {"C", "O"}, optional
        See the module notes.
    method : {"verlet", "adaptive"}, optional
        Velocity Verlet (damping implicit, exact for the linear velocity term) with a fixed
        step per sphere, or the DOP853 reference with events (``rtol``, ``atol``) whose
        turning-point state is also tested against the break overlap.
    dt_bar : float, optional
        Fixed step; default ``min(T_C, t_Hertz(v0)) / steps_per_period`` with ``T_C`` the
        contact time of the critical excursion C -> D and ``t_Hertz`` the elastic Hertz
        impact duration at ``v0`` (:func:`~katimage.simulate.jkr_force.contact_time_bar`,
        :func:`~katimage.simulate.jkr_force.hertz_contact_time_bar`).
    steps_per_period : int, optional
        ``N`` of the default step, >= 200.

    Returns
    -------
    Excursion
    """
    alpha, g_bar = float(alpha), float(g_bar)
    _check(break_at, method, start, alpha, g_bar)
    x, v = _initial(v0_bar, start, g_bar)
    x_break = special_point(break_at).delta
    if method == "adaptive":
        return _adaptive(x, v, x_break, alpha, g_bar, rtol, atol)
    if dt_bar is None:
        if int(steps_per_period) < 200:
            raise InputError(f"steps_per_period = {steps_per_period!r} must be >= 200")
        dt = np.minimum(contact_time_bar(), hertz_contact_time_bar(np.abs(v))) / int(steps_per_period)
    else:
        if not (dt_bar > 0 and math.isfinite(dt_bar)):
            raise InputError(f"dt_bar = {dt_bar!r} must be finite and > 0")
        dt = np.full_like(x, float(dt_bar))
    return _verlet(x, v, x_break, special_point(break_at).u, alpha, g_bar, dt)


def _multisect(detached_at, lo: float, hi: float, n_points: int, rtol: float) -> tuple[float, float]:
    """Bracket the switch of a monotone detached(v) predicate to ``hi - lo <= rtol hi``."""
    while not detached_at(np.array([hi]))[0]:
        lo, hi = hi, 2.0 * hi
    while detached_at(np.array([lo]))[0]:
        lo, hi = 0.5 * lo, lo
    while hi - lo > rtol * hi:
        grid = np.linspace(lo, hi, n_points + 2)[1:-1]
        det = detached_at(grid)
        k = int(np.argmax(det)) if det.any() else n_points
        hi = grid[k] if k < n_points else hi
        lo = grid[k - 1] if k > 0 else lo
    return lo, hi


def critical_speed_bar(
    break_at: str = "D",
    alpha: float = 0.0,
    g_bar: float = 0.0,
    start: str = "C",
    method: str = "verlet",
    dt_bar: float | None = None,
    steps_per_period: int = 200,
    rtol: float = 1e-9,
) -> float:
    """Smallest normalised initial speed that detaches, by bisection (cached).

    For the KAT start ``"C"`` undamped with break at D it equals ``sqrt(2 * 1.0107)``
    (Eq. 9-10); for ``start = "O"`` it is the normalised sticking velocity.

    Parameters
    ----------
    break_at, alpha, g_bar, start, method, dt_bar, steps_per_period
        As :func:`excursion`.
    rtol : float, optional
        Relative width of the final bracket.

    Returns
    -------
    float
        The midpoint of the final bracket.
    """
    alpha, g_bar = float(alpha), float(g_bar)
    _check(break_at, method, start, alpha, g_bar)
    dt_bar = None if dt_bar is None else float(dt_bar)
    return _critical_speed(break_at, alpha, g_bar, start, method, dt_bar, int(steps_per_period), float(rtol))


@lru_cache(maxsize=128)
def _critical_speed(break_at, alpha, g_bar, start, method, dt_bar, steps_per_period, rtol) -> float:
    kwargs = dict(break_at=break_at, alpha=alpha, g_bar=g_bar, start=start, method=method, dt_bar=dt_bar,
                  steps_per_period=steps_per_period)
    x0 = equilibrium_delta_bar(g_bar) if start == "C" else 0.0
    guess = math.sqrt(2.0 * max(special_point(break_at).u - float(jkr_energy_bar(stable_u(x0))) - g_bar * x0, 1e-3))
    n_points = 1 if method == "adaptive" else 31
    lo, hi = _multisect(lambda v: excursion(v, **kwargs).detached, 0.98 * guess, 1.1 * guess, n_points, rtol)
    return float(0.5 * (lo + hi))
