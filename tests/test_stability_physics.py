"""Stability of the physics core at extreme magnitudes, float32 inputs and the JKR special points.

Every call ends in a finite, positive number or an :class:`InputError` naming the
parameter; nothing returns NaN or inf, and no RuntimeWarning escapes (pytest turns
katimage RuntimeWarnings into errors; the tests also count all warnings).
"""

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from katimage.errors import InputError
from katimage.physics import (
    ContactPair,
    Material,
    a0_from_gamma,
    critical_energy_J,
    dc_from_gamma,
    gamma_a0_rel_uncertainty,
    gamma_dc_rel_uncertainty,
    gamma_from_a0,
    gamma_from_dc,
    gamma_td,
    hertz_contact_time_s,
    kinetic_energy_J,
    material,
)
from katimage.physics import jkr


def _log_uniform(lo_exp: float, hi_exp: float):
    return st.floats(lo_exp, hi_exp).map(lambda e: 10.0**e)


GAMMA = _log_uniform(-6, 4)  # J/m2
RADIUS = _log_uniform(-8, -2)  # m
VELOCITY = _log_uniform(-3, 3)  # m/s
MODULUS = _log_uniform(6, 12)  # Pa
DENSITY = _log_uniform(2, 4.3)  # kg/m3
FAST = settings(max_examples=60, deadline=None)


def _finite_positive(*values):
    for v in values:
        arr = np.asarray(v, dtype=np.float64)
        assert np.all(np.isfinite(arr)) and np.all(arr > 0), v


# ---------------------------------------------------------------- extreme magnitudes


@FAST
@given(GAMMA, RADIUS, VELOCITY, MODULUS, DENSITY)
def test_every_equation_is_finite_over_the_envelope(gamma, R, v, E, rho):
    K = 4.0 / 3.0 * E
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        d_c = dc_from_gamma(gamma, v, K, rho)
        a0 = a0_from_gamma(gamma, R, K)
        values = (
            d_c,
            gamma_from_dc(d_c, v, K, rho),
            a0,
            gamma_from_a0(a0, R, K),
            hertz_contact_time_s(R, rho, E, v),
            kinetic_energy_J(R, rho, v),
            critical_energy_J(gamma, R, K),
            jkr.energy_unit_J(gamma, R, K),
            jkr.delta_unit_m(gamma, R, K),
            jkr.force_unit_N(gamma, R),
            gamma_td(R, rho, v, hertz_contact_time_s(R, rho, E, v) / 2),
        )
    assert not caught, [str(w.message) for w in caught]
    _finite_positive(*values)
    assert gamma_from_dc(d_c, v, K, rho) == pytest.approx(gamma, rel=1e-11)
    assert gamma_from_a0(a0, R, K) == pytest.approx(gamma, rel=1e-11)


@FAST
@given(GAMMA, VELOCITY, MODULUS, DENSITY)
def test_energy_balance_holds_at_the_critical_diameter(gamma, v, E, rho):
    """At d_C the kinetic energy equals the barrier (Eq. 9-12), at any magnitude."""
    K = 4.0 / 3.0 * E
    R_c = dc_from_gamma(gamma, v, K, rho) / 2
    T = kinetic_energy_J(R_c, rho, v)
    T_crit = critical_energy_J(gamma, R_c, K)
    assert math.log(T) == pytest.approx(math.log(T_crit), abs=1e-9)


@pytest.mark.parametrize("break_at", ["D", "E", "O"])
def test_extreme_corners_for_every_break_point(break_at):
    for gamma in (1e-6, 1e4):
        for v in (1e-3, 1e3):
            for K in (1e6, 1.4e12):
                d = dc_from_gamma(gamma, v, K, 1e2, break_at)
                _finite_positive(d, critical_energy_J(gamma, d / 2, K, break_at))
                assert gamma_from_dc(d, v, K, 1e2, break_at) == pytest.approx(gamma, rel=1e-11)


def test_contact_pair_with_extreme_materials():
    soft = Material("gel", 1e2, 1e6, 0.49)
    stiff = Material("diamond-like", 2e4, 1.2e12, -0.9)
    for pair in (ContactPair(soft, stiff), ContactPair(stiff, soft), ContactPair(stiff, stiff)):
        _finite_positive(pair.K_Pa, pair.E_star_Pa)
        for d in (2e-8, 2e-2):
            for v in (1e-3, 1e3):
                _finite_positive(pair.gamma_from_dc(d, v), pair.gamma_td(d, v), pair.contact_time_s(d, v))
        _finite_positive(pair.gamma_from_a0(1e-9, 1e-8), pair.a0_from_gamma(1e4, 1e-2))


# ---------------------------------------------------------------- float32 inputs


@FAST
@given(GAMMA, RADIUS, VELOCITY)
def test_float32_inputs_give_float64_results_equal_to_float32_precision(gamma, R, v):
    pair = ContactPair(material("316L"), material("UPVC"))
    K, rho = pair.K_Pa, pair.rho_kg_m3
    f32 = np.float32
    d_c = dc_from_gamma(f32(gamma), f32(v), f32(K), f32(rho))
    assert isinstance(d_c, float)
    ref = dc_from_gamma(float(f32(gamma)), float(f32(v)), float(f32(K)), float(f32(rho)))
    assert d_c == pytest.approx(ref, rel=1e-12)
    a0 = a0_from_gamma(f32(gamma), f32(R), f32(K))
    assert isinstance(a0, float) and np.isfinite(a0)
    arr = gamma_from_dc(np.array([d_c, 2 * d_c], dtype=np.float32), f32(v), K, rho)
    assert arr.dtype == np.float64 and np.all(np.isfinite(arr))
    assert arr[1] / arr[0] == pytest.approx(2.0, rel=1e-6)


def test_float32_extremes_do_not_overflow():
    """float32 cannot hold R^4 Gamma^5 products; the log-space evaluation must not care."""
    f32 = np.float32
    u = jkr.energy_unit_J(f32(1e-6), f32(1e-8), f32(1.4e12))
    _finite_positive(u)
    _finite_positive(kinetic_energy_J(f32(1e-8), f32(1e2), f32(1e-3)))
    _finite_positive(gamma_from_a0(f32(1e-10), f32(1e-2), f32(1e6)))
    _finite_positive(hertz_contact_time_s(f32(1e-8), f32(1e2), f32(1e12), f32(1e3)))


@pytest.mark.parametrize("bad", [np.float32("nan"), np.float32("inf"), np.float32(0), np.float32(-1)])
def test_float32_invalid_values_are_input_errors(bad):
    with pytest.raises(InputError, match="d_c_m"):
        gamma_from_dc(bad, 1.0, 4e9, 8000.0)
    with pytest.raises(InputError, match="R_m"):
        a0_from_gamma(1.0, np.array([1e-5, bad]), 4e9)


def test_uncertainties_at_extremes_are_finite():
    _finite_positive(gamma_dc_rel_uncertainty(1e-3, 1e-6, 1e-8, 1e-12))
    _finite_positive(gamma_a0_rel_uncertainty(1e-10, 1e-12, 1e-2, 1e-5))
    assert gamma_dc_rel_uncertainty(1e3, 0.0, 1e-2, 0.0) == 0.0


# ---------------------------------------------------------------- JKR special points

P1_D = jkr.special_point("D").p1
NEAR_D = st.floats(-1e-3, 1e-3).map(lambda e: P1_D * (1.0 + e))


@settings(max_examples=80, deadline=None)
@given(NEAR_D)
def test_overlap_has_its_minimum_at_D(p1):
    """delta(P1) >= delta_D near P1 = 1/18, in float64 and float32."""
    D = jkr.special_point("D")
    for x in (p1, np.float32(p1)):
        d = jkr.overlap(x)
        assert np.isfinite(d)
        assert d >= D.delta - 1e-12
        u = jkr.internal_energy(x)
        assert np.isfinite(u) and abs(u - D.u) < 1e-3


@settings(max_examples=80, deadline=None)
@given(st.floats(-1e-4, 1e-4))
def test_delta_near_delta_D_is_two_sided_quadratic(eps):
    """Just above the minimum overlap there are two P1 (stable and unstable branch)."""
    D = jkr.special_point("D")
    h = abs(eps) * P1_D
    lo, hi = jkr.overlap(P1_D - h), jkr.overlap(P1_D + h)
    assert lo >= D.delta - 1e-13 and hi >= D.delta - 1e-13
    # second derivative of delta at D is positive: the excess grows like h^2
    assert max(lo, hi) - D.delta <= 10.0 * (h / P1_D) ** 2 + 1e-13


def test_special_points_vectorised_and_at_branch_point():
    D, C = jkr.special_point("D"), jkr.special_point("C")
    p1 = np.array([0.0, 1e-300, 1e-30, D.p1, C.p1, 1e6], dtype=np.float64)
    for f in (jkr.overlap, jkr.internal_energy, jkr.load):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            out = f(p1)
        assert not caught and np.all(np.isfinite(out)), (f.__name__, out)
    assert jkr.barrier("D") == pytest.approx(1.0107, abs=5e-5)



@pytest.mark.parametrize("bad", [-0.1, float("inf"), float("nan")])
def test_jkr_curve_rejects_invalid_p1(bad):
    for f in (jkr.overlap, jkr.internal_energy, jkr.load):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with pytest.raises(InputError, match="p1"):
                f(bad)



@pytest.mark.parametrize("bad", [0.0, -1.0])
def test_jkr_units_reject_non_positive_gamma(bad):
    with pytest.raises(InputError, match="gamma"):
        jkr.delta_unit_m(bad, 1e-5, 4e9)
    with pytest.raises(InputError, match="gamma"):
        jkr.force_unit_N(bad, 1e-5)
