"""Tests of katimage.simulate: JKR force, damping, excursions, simulated d_C vs Eq. 12, CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import integrate

from katimage.errors import InputError
from katimage.physics import ContactPair, material
from katimage.physics.jkr import barrier, force_unit_N, special_point
from katimage.simulate import (
    ImpactModel,
    critical_speed_bar,
    damping_coefficient,
    dem_gamma_input,
    excursion,
    hertz_restitution,
    jkr_force_N,
    sticking_velocity_coefficient,
)
from katimage.simulate.damping import edem_damping_coefficient
from katimage.simulate.dynamics import _hermite_min
from katimage.simulate.jkr_force import (
    U_D,
    contact_time_bar,
    jkr_energy_bar,
    jkr_force_bar,
    stable_u,
)

STEEL_UPVC = ContactPair(material("316L"), material("UPVC"))
STEEL_GLASS = ContactPair(material("316L"), material("borosilicate"))
GLASS_GLASS = ContactPair(material("borosilicate"), material("borosilicate"))


def _cases():
    """(pair, Gamma, v): the acceptance's material/velocity sets."""
    g_glass = GLASS_GLASS.gamma_from_dc(66.4e-6, 1.8)  # Table 2, first column
    return [
        (STEEL_UPVC, 17.53, 1.40),
        (STEEL_GLASS, STEEL_GLASS.gamma_from_dc(52.9e-6, 2.21), 2.21),
        (STEEL_GLASS, STEEL_GLASS.gamma_from_dc(35.6e-6, 2.96), 2.96),
        (GLASS_GLASS, g_glass, 1.8),
    ]


# --- JKR force ----------------------------------------------------------------------------


def test_stable_u_solves_the_overlap_relation_on_the_stable_branch():
    d = np.concatenate([np.linspace(special_point("D").delta, 3.0, 5001), np.geomspace(3.0, 1e6, 200)])
    u = stable_u(d)
    assert np.all(u >= U_D)
    assert np.all(np.diff(u) >= 0)
    res = np.abs(3 * u**4 - math.sqrt(8) * u - d)
    assert np.all(res <= 1e-12 * np.maximum(1.0, np.abs(d)))
    # special points come back (P1 = u^6)
    for label in "CEO":
        assert stable_u(special_point(label).delta) ** 6 == pytest.approx(special_point(label).p1, rel=1e-9)
    # below the snap-off overlap there is no stable contact: clipped to u_D, no NaN
    assert stable_u(special_point("D").delta - 0.5) == U_D


def test_force_is_the_derivative_of_the_internal_energy():
    d = np.linspace(-1.2, 4.0, 41)
    h = 1e-6
    p, u = jkr_force_bar(d)
    dU = (jkr_energy_bar(stable_u(d + h)) - jkr_energy_bar(stable_u(d - h))) / (2 * h)
    np.testing.assert_allclose(p, dU, rtol=1e-6, atol=1e-8)


def test_contact_formation_force_is_eight_ninths_of_pull_off_and_hertz_for_zero_gamma():
    g, R, K = 17.53, 23e-6, STEEL_UPVC.K_Pa
    d = np.linspace(special_point("D").delta, 0.0, 2001) * np.cbrt(math.pi**2 * g**2 * R / (3 * K**2))
    f = jkr_force_N(d, R, K, g)
    pull_off = f.min()
    assert pull_off / force_unit_N(g, R) == pytest.approx(-0.5, rel=1e-6)
    assert jkr_force_N(0.0, R, K, g) / force_unit_N(g, R) == pytest.approx(8 / 9 * special_point("E").p, rel=1e-12)
    assert jkr_force_N(-1e-6, R, K, g) == 0.0  # past snap-off
    assert jkr_force_N(1e-8, R, K, 0.0) == pytest.approx(K * math.sqrt(R) * 1e-12, rel=1e-12)
    assert jkr_force_N(-1e-8, R, K, 0.0) == 0.0


# --- damping ------------------------------------------------------------------------------


@pytest.mark.parametrize("e", [0.1, 0.5, 0.9, 0.999])
def test_hertz_restitution_reproduced_in_si_units(e):
    """Independent dimensional impact (steel on UPVC, R = 20 um, 1.3 m/s): e within 1e-6."""
    alpha = damping_coefficient(e)
    R, rho, Es, v = 20e-6, 7980.0, STEEL_UPVC.E_star_Pa, 1.3
    m = 4 / 3 * math.pi * R**3 * rho
    scale = (m**2 / (R * Es**2 * v)) ** 0.2

    def rhs(t, y):
        x = max(y[0], 0.0)
        a = math.sqrt(R * x)
        return (y[1], (-(4 / 3) * Es * math.sqrt(R) * x**1.5 - alpha * math.sqrt(m * 2 * Es * a) * y[1]) / m)

    def out(t, y):
        return y[0]

    out.terminal, out.direction = True, -1
    sol = integrate.solve_ivp(rhs, (0, 50 * scale), (0.0, v), method="DOP853", rtol=1e-12, atol=1e-22, events=out)
    assert -sol.y_events[0][0][1] / v == pytest.approx(e, abs=1e-6)
    assert hertz_restitution(alpha) == pytest.approx(e, abs=1e-9)
    assert alpha == pytest.approx(edem_damping_coefficient(e), rel=1e-8)


def test_no_damping_for_unit_restitution_and_errors():
    assert damping_coefficient(1.0) == 0.0
    assert hertz_restitution(0.0) == 1.0
    with pytest.raises(InputError, match="restitution"):
        damping_coefficient(1.2)
    with pytest.raises(InputError, match="restitution"):
        damping_coefficient(0.0)


# --- excursions ---------------------------------------------------------------------------


def test_detachment_just_above_and_capture_just_below_the_barrier():
    for method in ("adaptive", "verlet"):
        for b in "DEO":
            c = barrier(b)
            ex = excursion(np.sqrt(2 * np.array([c + 1e-4, c - 1e-4])), break_at=b, method=method)
            assert ex.detached.tolist() == [True, False], (method, b)
            # residual kinetic energy 1e-4 U_bar (Verlet: within its energy error)
            assert 0.5 * ex.v_res_bar[0] ** 2 == pytest.approx(1e-4, rel=1e-5 if method == "adaptive" else 0.5)
            assert ex.v_res_bar[1] == 0.0


def test_shallow_excursion_below_the_break_point_is_detected():
    # adaptive: 1e-9 above the barrier of E the dip below E is far shorter than a step
    ex = excursion(math.sqrt(2 * (barrier("E") + 1e-9)), break_at="E", method="adaptive")
    assert ex.detached[0]
    # Hermite interpolant: both ends above 0, an interior minimum of -0.125
    m = _hermite_min(np.array([0.1]), np.array([-1.0]), np.array([0.1]), np.array([1.0]), np.array([1.0]))
    assert m[0] == pytest.approx(0.1 - 0.25, abs=1e-12)


def test_undamped_energy_is_conserved():
    c = barrier("D")
    v0 = np.sqrt(2 * c * np.linspace(0.1, 2.0, 12))
    ad = excursion(v0, method="adaptive")
    assert ad.energy_drift_bar.max() < 1e-9
    vv = excursion(v0, dt_bar=contact_time_bar() / 200)
    assert np.all(vv.energy_drift_bar / (0.5 * v0**2) < 1e-4)
    assert ad.detached.tolist() == vv.detached.tolist()


def test_contact_time_is_the_duration_of_the_critical_excursion():
    ex = excursion(math.sqrt(2 * (barrier("D") + 1e-10)), method="adaptive")
    assert ex.detached[0]
    assert ex.t_bar[0] == pytest.approx(contact_time_bar("D"), rel=2e-3)


# --- simulated d_C vs Eq. 12 --------------------------------------------------------------


@pytest.mark.parametrize("case", range(4))
def test_simulated_critical_radius_equals_eq12_undamped_break_at_D(case):
    pair, gamma, v = _cases()[case]
    ad = ImpactModel(pair, gamma, v, method="adaptive")
    d12 = ad.d_c_eq12_m()
    assert ad.critical_diameter_m() / d12 == pytest.approx(1.0, abs=1e-6)
    vv = ImpactModel(pair, gamma, v, dt_over_T_C=1 / 200)
    assert vv.critical_diameter_m() / d12 == pytest.approx(1.0, abs=5e-4)
    # particle by particle around d_C
    t = ad.simulate(d12 * np.array([1 - 1e-5, 1 + 1e-5]))
    assert t["detached"].tolist() == [False, True]


def test_paper_diameter_for_glass_table_2():
    pair, gamma, v = _cases()[3]
    assert ImpactModel(pair, gamma, v, method="adaptive").critical_diameter_m() == pytest.approx(66.4e-6, rel=1e-6)


def test_break_point_ratios():
    pair, gamma, v = _cases()[0]
    d = {b: ImpactModel(pair, gamma, v, break_at=b, method="adaptive").critical_diameter_m() for b in "DEO"}
    assert d["E"] / d["D"] == pytest.approx(0.8025, abs=5e-4)
    assert d["O"] / d["D"] == pytest.approx(0.5715, abs=5e-4)
    for b in "EO":  # and exactly the energy balance of that break point
        assert d[b] / d["D"] == pytest.approx((barrier(b) / barrier("D")) ** 0.6, rel=1e-6)


def test_damping_makes_particles_stickier():
    pair, gamma, v = _cases()[0]
    for method in ("adaptive", "verlet"):
        m = ImpactModel(pair, gamma, v, restitution=0.99, method=method)
        assert m.critical_diameter_m() / m.d_c_eq12_m() == pytest.approx(1.0075, abs=1e-3)


def test_sticking_velocity_coefficient():
    c = sticking_velocity_coefficient()
    assert c == pytest.approx(1.8402, abs=1e-4)
    v_bar = critical_speed_bar(start="O", method="adaptive")
    assert 0.5 * v_bar**2 == pytest.approx(special_point("D").u - special_point("O").u, rel=1e-8)
    # in SI, for one particle
    g, R = 17.53, 23e-6
    v_s = ImpactModel(STEEL_UPVC, g, 1.4, method="adaptive").sticking_velocity_m_s(2 * R)
    expect = c * (g**5 / (STEEL_UPVC.rho_kg_m3**3 * STEEL_UPVC.E_star_Pa**2 * R**5)) ** (1 / 6)
    assert v_s == pytest.approx(expect, rel=1e-9)


def test_gravity_helps_detachment_slightly():
    pair, gamma, v = _cases()[0]
    free = ImpactModel(pair, gamma, v, method="adaptive").critical_diameter_m()
    grav = ImpactModel(pair, gamma, v, method="adaptive", gravity_m_s2=9.80665).critical_diameter_m(rtol=1e-8)
    assert 0 < (free - grav) / free < 1e-4


def test_residual_velocity_grows_towards_the_impact_velocity():
    pair, gamma, v = _cases()[0]
    res = ImpactModel(pair, gamma, v).run(np.linspace(30e-6, 300e-6, 40))
    t = res.table
    vr = t["v_res_m_s"][t["detached"]]
    assert np.all(np.diff(vr) > 0) and vr[-1] < v and vr[-1] > 0.85 * v
    assert np.all(t["v_res_m_s"][~t["detached"]] == 0)
    assert np.all(t["d_um"][t["detached"]] > res.d_c_um) and np.all(t["d_um"][~t["detached"]] < res.d_c_um)


def test_dem_conventions_and_input_errors():
    assert dem_gamma_input(17.53) == 17.53
    assert dem_gamma_input(17.53, "surface_energy_per_surface") == pytest.approx(8.765)
    with pytest.raises(InputError, match="convention"):
        dem_gamma_input(1.0, "nope")
    with pytest.raises(InputError, match="break_at"):
        ImpactModel(STEEL_UPVC, 17.53, 1.4, break_at="X")
    with pytest.raises(InputError, match="gamma_J_m2"):
        ImpactModel(STEEL_UPVC, 0.0, 1.4)
    with pytest.raises(InputError, match="steps_per_period"):
        excursion(1.0, steps_per_period=100)


# --- CLI and figure -----------------------------------------------------------------------


def _cli(capsys, *extra):
    from katimage.cli.main import main

    argv = ["simulate", "--particle", "316L", "--substrate", "UPVC", "--gamma-J-m2", "17.53", "--velocity", "1.4", *extra]
    code = main(argv)
    return code, capsys.readouterr()


def test_cli_json_and_plot(capsys, tmp_path):
    png = tmp_path / "fig14.png"
    code, out = _cli(capsys, "--json", "--n-particles", "8", "--plot", str(png))
    assert code == 0
    data = json.loads(out.out)
    assert data["d_c_um"] == pytest.approx(data["d_c_eq12_um"], rel=5e-4)
    assert data["d_c_eq12_um"] == pytest.approx(STEEL_UPVC.dc_from_gamma(17.53, 1.4) * 1e6, rel=1e-12)
    assert len(data["particles"]) == 8
    assert {"d_um", "detached", "v_res_m_s"} <= set(data["particles"][0])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_text_break_and_errors(capsys):
    code, out = _cli(capsys, "--break-at", "E", "--restitution", "0.99", "--n-particles", "3", "--d-um-range", "30", "50")
    assert code == 0 and "d_C simulated" in out.out and "break at E" in out.out
    code, out = _cli(capsys, "--d-um-range", "50", "30")
    assert code == 2 and "--d-um-range" in out.err
    code, out = _cli(capsys, "--restitution", "1.5")
    assert code == 2 and "--restitution" in out.err


def test_figure_marks_both_critical_diameters():
    from matplotlib.figure import Figure

    from katimage.simulate.figure import residual_velocity_figure

    res = ImpactModel(STEEL_UPVC, 17.53, 1.4).run(np.linspace(30e-6, 72e-6, 6))
    fig = residual_velocity_figure(res)
    assert isinstance(fig, Figure)
    xs = [ln.get_xdata()[0] for ln in fig.axes[0].lines if len(ln.get_xdata()) == 2 and ln.get_xdata()[0] == ln.get_xdata()[1]]
    assert any(x == pytest.approx(res.d_c_um) for x in xs) and any(x == pytest.approx(res.d_c_eq12_um) for x in xs)
