"""Stability of the JKR impact simulation in stiff and extreme cases.

Stiff (E = 1.2e12 Pa) and soft (1e6 Pa) bodies, Gamma 1e-6..1e4 J/m2, v 1e-3..1e3 m/s,
heavy damping: the simulated d_C is finite and positive, equals Eq. 12 without
damping, exceeds it with damping, and the simulation table is finite.
"""

import warnings

import numpy as np
import pytest

from katimage.physics import ContactPair, Material, material
from katimage.simulate.impact import ImpactModel

STIFF = Material("stiff", 2e4, 1.2e12, 0.2)
SOFT = Material("soft", 1e2, 1e6, 0.49)
PAIRS = {
    "stiff-stiff": ContactPair(STIFF, STIFF),
    "soft-soft": ContactPair(SOFT, SOFT),
    "stiff-on-soft": ContactPair(STIFF, SOFT),
    "316L-UPVC": ContactPair(material("316L"), material("UPVC")),
}
LOADS = [(1e-6, 1e3), (1e4, 1e-3), (17.0, 1.4)]


@pytest.mark.parametrize("method", ["verlet", "adaptive"])
@pytest.mark.parametrize("gamma,v", LOADS)
@pytest.mark.parametrize("pair", sorted(PAIRS))
def test_extreme_impacts_are_finite_and_match_eq12(pair, gamma, v, method):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = ImpactModel(PAIRS[pair], gamma, v, method=method)
        d_c = model.critical_diameter_m()
        table = model.simulate(np.array([0.5, 2.0]) * model.d_c_eq12_m())
    assert not caught, [str(w.message) for w in caught]
    assert np.isfinite(d_c) and d_c > 0
    assert d_c / model.d_c_eq12_m() == pytest.approx(1.0, rel=1e-4)
    assert list(table["detached"]) == [False, True]
    table.to_csv()  # refuses NaN/inf


@pytest.mark.parametrize("restitution", [0.01, 0.3])
@pytest.mark.parametrize("pair", ["stiff-stiff", "soft-soft"])
def test_heavy_damping_makes_particles_stickier(pair, restitution):
    model = ImpactModel(PAIRS[pair], 17.0, 1.4, restitution=restitution, method="adaptive")
    ratio = model.critical_diameter_m() / model.d_c_eq12_m()
    assert np.isfinite(ratio) and ratio > 1.0
