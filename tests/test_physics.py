"""Physics core: Eq. 4-17 against closed forms, the paper's Table 2, and Sec. 4.1/4.2."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from katimage.errors import ConfigError, InputError
from katimage.physics import (
    ContactPair,
    a0_from_gamma,
    contact_modulus_K,
    critical_energy_J,
    dc_from_gamma,
    gamma_a0_rel_uncertainty,
    gamma_dc_rel_uncertainty,
    gamma_from_a0,
    gamma_from_dc,
    kinetic_energy_J,
    material,
    material_from_table,
    velocity_from_drop_height,
)
from katimage.physics import jkr

# ---------------------------------------------------------------- JKR special points


def test_point_C_is_equilibrium_at_zero_load():
    C = jkr.special_point("C")
    assert C.p1 == pytest.approx(2.0, abs=1e-12)
    assert C.u == pytest.approx(-1.2 * 2 ** (-1 / 3), abs=1e-12)
    assert C.u == pytest.approx(-0.95244, abs=5e-6)  # the paper's value
    assert C.p == pytest.approx(0.0, abs=1e-12)


def test_point_D_is_minimum_overlap():
    D = jkr.special_point("D")
    assert D.p1 == pytest.approx(1 / 18, abs=1e-14)
    assert D.delta == pytest.approx(-((9 / 4) ** (1 / 3)), abs=1e-12)
    assert D.u == pytest.approx(0.05824, abs=5e-6)
    # it is a minimum of delta
    assert jkr.overlap(D.p1 * 1.01) > D.delta and jkr.overlap(D.p1 * 0.99) > D.delta


def test_points_E_and_O():
    E = jkr.special_point("E")
    assert E.p1 == pytest.approx(0.5, abs=1e-12)
    assert E.p == pytest.approx(-0.5, abs=1e-12)  # pull-off force = 3/2 pi Gamma R
    O = jkr.special_point("O")
    assert O.p1 == pytest.approx(8 / 9, abs=1e-12)
    assert O.delta == pytest.approx(0.0, abs=1e-12)
    assert O.p == pytest.approx(8 / 9 - math.sqrt(16 / 9), abs=1e-12)  # -4/9: 8/9 of pull-off


def test_barrier_to_1e7():
    assert jkr.barrier("D") == pytest.approx(1.0106793, abs=1e-7)
    # closed form: U_D - U_C with P1 = 1/18 and 2
    p = 1 / 18
    u_d = 1.2 * p ** (5 / 3) + p ** (2 / 3) - 2**1.5 * p ** (7 / 6)
    assert jkr.barrier("D") == pytest.approx(u_d + 1.2 * 2 ** (-1 / 3), abs=1e-13)


def test_barrier_rejects_unknown_point():
    with pytest.raises(ValueError):
        jkr.barrier("X")


def test_internal_energy_is_finite_at_zero_and_matches_eq6():
    assert jkr.internal_energy(0.0) == 0.0
    p1 = np.array([0.01, 0.3, 2.0, 7.5])
    eq6 = (1.2 * p1**2 + p1 - (2 * p1) ** 1.5) / p1 ** (1 / 3)
    np.testing.assert_allclose(jkr.internal_energy(p1), eq6, rtol=1e-13)


def test_units_consistent():
    g, R, K = 17.5, 23e-6, 4.3e9
    assert jkr.energy_unit_J(g, R, K) == pytest.approx(jkr.force_unit_N(g, R) * jkr.delta_unit_m(g, R, K), rel=1e-12)


def test_energy_balance_defines_eq12():
    """T (Eq. 11) at R_c equals the barrier energy (Eq. 10): Eq. 12 is their solution."""
    pair = ContactPair(material("316L"), material("UPVC"))
    v, gamma = 1.4, 17.53
    R_c = pair.dc_from_gamma(gamma, v) / 2
    T = kinetic_energy_J(R_c, pair.rho_kg_m3, v)
    assert T == pytest.approx(critical_energy_J(gamma, R_c, pair.K_Pa), rel=1e-12)


# ---------------------------------------------------------------- materials, K


def test_K_316L_on_UPVC():
    K = contact_modulus_K(material("316L"), material("UPVC"))
    assert K == pytest.approx(4.334e9, rel=1e-3)


def test_unknown_material_lists_builtins():
    with pytest.raises(ConfigError, match="316L, borosilicate, UPVC"):
        material("unobtainium")


def test_material_from_table_custom_and_override():
    m = material_from_table({"rho_kg_m3": 1000, "E_Pa": 1e9, "nu": 0.3}, where="particle")
    assert m.rho_kg_m3 == 1000.0
    m2 = material_from_table({"material": "316L", "E_Pa": 2e11})
    assert m2.E_Pa == 2e11 and m2.rho_kg_m3 == 7980.0
    with pytest.raises(ConfigError, match="missing E_Pa"):
        material_from_table({"rho_kg_m3": 1000, "nu": 0.3})
    with pytest.raises(ConfigError, match="nu"):
        material_from_table({"rho_kg_m3": 1000, "E_Pa": 1e9, "nu": 0.5})
    with pytest.raises(ConfigError, match="unknown key"):
        material_from_table({"material": "316L", "density": 3})


# ---------------------------------------------------------------- Table 2 of the paper

TABLE2 = [
    # v_i [m/s], d_c [um], Gamma Eq.12, t_r [ns] (printed "ps"), Gamma_td Eq.17
    (1.8, 66.4, 44.8, 201.3, 44.0),
    (2.3, 63.8, 57.7, 184.2, 56.7),
    (3.0, 59.8, 74.5, 163.7, 73.1),
    (4.1, 53.0, 96.0, 136.3, 94.3),
    (4.8, 47.5, 103.9, 118.4, 102.1),
    (5.4, 42.3, 106.6, 103.0, 104.7),
    (6.0, 37.3, 106.7, 88.9, 104.8),
]


@pytest.mark.parametrize("v, d_um, gamma, t_ns, gamma_td", TABLE2)
def test_table2(v, d_um, gamma, t_ns, gamma_td):
    glass = material("borosilicate")
    pair = ContactPair(glass, glass)
    d_m = d_um * 1e-6
    assert pair.gamma_from_dc(d_m, v) == pytest.approx(gamma, abs=0.05)
    assert pair.contact_time_s(d_m, v) * 1e9 == pytest.approx(t_ns, abs=0.05)
    assert pair.gamma_td(d_m, v) == pytest.approx(gamma_td, abs=0.05)


def test_gamma_td_is_about_1p8_percent_below_eq12():
    glass = material("borosilicate")
    pair = ContactPair(glass, glass)
    ratios = [pair.gamma_td(d * 1e-6, v) / pair.gamma_from_dc(d * 1e-6, v) for v, d, *_ in TABLE2]
    assert np.allclose(ratios, ratios[0], rtol=1e-9)  # a constant ratio: both scale as v^(6/5) R_c
    assert 1 - ratios[0] == pytest.approx(0.018, abs=0.001)


# ---------------------------------------------------------------- the paper's known discrepancies


def test_sec41_computed_not_printed():
    """Sec. 4.1: 1.40 m/s, d_C = 46 um, 316L on UPVC.

    Eq. 12 gives 17.18 J/m2. The paper prints 17.53, which corresponds to d_C = 46.95 um:
    d_C was read off a plot (KAT-method.md, "Known discrepancy"). The code computes.
    """
    pair = ContactPair(material("316L"), material("UPVC"))
    assert pair.gamma_from_dc(46e-6, 1.40) == pytest.approx(17.18, abs=0.005)
    assert pair.dc_from_gamma(17.53, 1.40) * 1e6 == pytest.approx(46.95, abs=0.005)


def test_sec42_cases_computed_not_printed():
    """Sec. 4.2 (316L on borosilicate): 107.6 and 102.8 J/m2; the paper prints 103.34 and 98.78."""
    pair = ContactPair(material("316L"), material("borosilicate"))
    assert pair.gamma_from_dc(52.9e-6, 2.21) == pytest.approx(107.6, abs=0.05)
    assert pair.gamma_from_dc(35.6e-6, 2.96) == pytest.approx(102.8, abs=0.05)


def test_drop_height():
    assert velocity_from_drop_height(0.1) == pytest.approx(math.sqrt(2 * 9.80665 * 0.1), rel=1e-15)


# ---------------------------------------------------------------- uncertainty


def test_uncertainty_eq12_and_eq14():
    assert gamma_dc_rel_uncertainty(2.0, 0.02, 50e-6, 0.0) == pytest.approx(1.2 * 0.01)
    assert gamma_dc_rel_uncertainty(2.0, 0.0, 50e-6, 1e-6) == pytest.approx(0.02)
    assert gamma_a0_rel_uncertainty(3e-6, 0.03e-6, 20e-6, 0.0) == pytest.approx(0.03)
    assert gamma_a0_rel_uncertainty(3e-6, 0.0, 20e-6, 0.2e-6) == pytest.approx(0.02)
    both = gamma_a0_rel_uncertainty(3e-6, 0.03e-6, 20e-6, 0.2e-6)
    assert both == pytest.approx(math.hypot(0.03, 0.02))


def test_uncertainty_matches_numerical_derivative():
    pair = ContactPair(material("316L"), material("UPVC"))
    v, d, h = 1.4, 46e-6, 1e-7
    dg_dd = (pair.gamma_from_dc(d + h, v) - pair.gamma_from_dc(d - h, v)) / (2 * h)
    dg_dv = (pair.gamma_from_dc(d, v + 1e-6) - pair.gamma_from_dc(d, v - 1e-6)) / 2e-6
    g = pair.gamma_from_dc(d, v)
    sd, sv = 1e-6, 0.03
    expected = math.hypot(dg_dd * sd, dg_dv * sv) / g
    assert gamma_dc_rel_uncertainty(v, sv, d, sd) == pytest.approx(expected, rel=1e-6)


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf")])
def test_invalid_inputs_raise(bad):
    with pytest.raises(InputError, match="d_c_m"):
        gamma_from_dc(bad, 1.0, 4e9, 8000)
    with pytest.raises(InputError, match="v_m_s"):
        gamma_from_dc(50e-6, bad, 4e9, 8000)
    with pytest.raises(InputError, match="a0_m"):
        gamma_from_a0(bad, 20e-6, 4e9)


# ---------------------------------------------------------------- property tests

gammas = st.floats(1e-3, 1e3)
radii = st.floats(1e-7, 1e-2)
velocities = st.floats(1e-2, 1e2)
moduli = st.floats(1e6, 1e12)
densities = st.floats(1e2, 2e4)


@settings(max_examples=300, deadline=None)
@given(gammas, velocities, moduli, densities)
def test_eq12_round_trip(gamma, v, E, rho):
    K = 4 / 3 * E
    d = dc_from_gamma(gamma, v, K, rho)
    assert np.isfinite(d) and d > 0
    back = gamma_from_dc(d, v, K, rho)
    assert back == pytest.approx(gamma, rel=1e-12)


@settings(max_examples=300, deadline=None)
@given(gammas, radii, moduli)
def test_eq14_round_trip(gamma, R, E):
    K = 4 / 3 * E
    a0 = a0_from_gamma(gamma, R, K)
    assert np.isfinite(a0) and a0 > 0
    assert gamma_from_a0(a0, R, K) == pytest.approx(gamma, rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(gammas, velocities, moduli, densities, st.floats(0.1, 10.0))
def test_eq12_exponents(gamma, v, E, rho, f):
    """R_c ∝ Gamma v^(-6/5) K^(-2/5) rho^(-3/5)."""
    K = 4 / 3 * E
    d0 = dc_from_gamma(gamma, v, K, rho)
    assert dc_from_gamma(gamma * f, v, K, rho) / d0 == pytest.approx(f, rel=1e-12)
    assert dc_from_gamma(gamma, v * f, K, rho) / d0 == pytest.approx(f ** (-6 / 5), rel=1e-12)
    assert dc_from_gamma(gamma, v, K * f, rho) / d0 == pytest.approx(f ** (-2 / 5), rel=1e-12)
    assert dc_from_gamma(gamma, v, K, rho * f) / d0 == pytest.approx(f ** (-3 / 5), rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(gammas, radii, moduli)
def test_energy_unit_never_overflows(gamma, R, E):
    u = jkr.energy_unit_J(gamma, R, 4 / 3 * E)
    assert np.isfinite(u) and u > 0


def test_arrays_are_accepted():
    pair = ContactPair(material("316L"), material("UPVC"))
    d = np.array([30e-6, 46e-6, 60e-6])
    g = pair.gamma_from_dc(d, 1.4)
    assert g.shape == (3,) and np.all(np.diff(g) > 0)
