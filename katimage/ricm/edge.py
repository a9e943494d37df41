"""The contact data an edge method sees, its result, and the base class of edge methods.

Edge methods are plugins of kind ``edge_method`` (built-ins in
``katimage.plugins.ricm_methods``: ``first_ring``, ``threshold_area``, ``jkr_fit``).
Each turns one contact window into a contact radius a0 with an uncertainty and a
status. The decision rule of katimage is applied here, for every method alike:

- ``a0 / r1 < resolvable_min`` (0.5): ``"not resolvable: ..."`` (no number),
- ``a0 / r1 < model_only_below`` (2): only a forward-model method counts; the others
  are ``"flagged: ..."``,

with ``r1 = sqrt(R lambda / (2 n1))`` the first bright ring of a rigid sphere.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar

import numpy as np

from katimage.registry import Plugin
from katimage.ricm.optics import Optics, first_ring_radius_um
from katimage.ricm.profile import RadialProfile, radial_profile

__all__ = ["ContactData", "EdgeResult", "EdgeMethod", "RESOLVABLE_MIN", "MODEL_ONLY_BELOW", "combine_status"]

#: a0 / r1 below this: not resolvable by RICM.
RESOLVABLE_MIN = 0.5
#: a0 / r1 below this: only the model fit counts.
MODEL_ONLY_BELOW = 2.0


@dataclass
class ContactData:
    """One contact window.

    Attributes
    ----------
    image : (M, N) ndarray
        Window intensities (float64; flat-field corrected when a flat was given).
    mask : (M, N) bool ndarray
        Valid pixels (False: saturated, outside the field, or nearer a neighbour).
    centre_px : (float, float)
        Sub-pixel centre (row, col) in window coordinates.
    px_um : float
        Pixel size [um/px].
    r_max_um : float
        Radius of the analysed disc [um].
    optics : Optics
    R_um : float or None
        Sphere radius [um] (None: unknown; only a method that fits R can work).
    a0_max_um : float
        Largest contact radius searched [um].
    R_err_um : float
        Standard uncertainty of the given R [um] (0: unknown).
    """

    image: np.ndarray
    mask: np.ndarray
    centre_px: tuple
    px_um: float
    r_max_um: float
    optics: Optics
    R_um: float | None = None
    a0_max_um: float = 8.0
    R_err_um: float = 0.0

    @cached_property
    def profile(self) -> RadialProfile:
        """Radial profile of the window (quarter-pixel bins, at least 0.02 um)."""
        return radial_profile(self.image, self.centre_px, self.px_um, self.r_max_um,
                              bin_um=max(self.px_um / 4, 0.02), mask=self.mask)

    @property
    def r1_um(self) -> float | None:
        return None if self.R_um is None else float(first_ring_radius_um(self.R_um, self.optics))


@dataclass(frozen=True)
class EdgeResult:
    """The a0 of one contact by one method.

    Attributes
    ----------
    a0_um, a0_err_um : float
        Contact radius and its standard uncertainty [um] (0 when not resolvable).
    status : str
        ``"ok"``, ``"flagged: <why>"`` or ``"not resolvable: <why>"``.
    method : str
        Edge method name.
    R_um, R_err_um : float or None
        Sphere radius used or fitted [um].
    extras : dict
        Method-specific diagnostics (chi2_red, circularity, a0_err_cov_um, ...).
    """

    a0_um: float
    a0_err_um: float
    status: str
    method: str
    R_um: float | None = None
    R_err_um: float = 0.0
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def resolved(self) -> bool:
        return not self.status.startswith("not resolvable")


def combine_status(flags: list[str], verdicts: list[str]) -> str:
    """``"not resolvable: ..."`` if any verdict, else ``"flagged: ..."`` if any flag, else ``"ok"``."""
    if verdicts:
        return "not resolvable: " + "; ".join(verdicts)
    if flags:
        return "flagged: " + "; ".join(flags)
    return "ok"


class EdgeMethod(Plugin):
    """Base class of RICM edge methods (kind ``edge_method``).

    Subclasses implement :meth:`estimate`, returning ``(a0_um, a0_err_um, flags,
    verdicts, extras)``; :meth:`measure` adds the decision rule and builds the result.
    ``model_based`` is True for forward-model methods (the only ones trusted for
    a0 / r1 < 2).
    """

    kind: ClassVar[str] = "edge_method"
    model_based: ClassVar[bool] = False

    def estimate(self, data: ContactData) -> tuple[float, float, list[str], list[str], dict]:
        raise NotImplementedError

    def measure(self, data: ContactData) -> EdgeResult:
        """a0 of one contact, with the decision rule applied (never NaN)."""
        a0, err, flags, verdicts, extras = self.estimate(data)
        flags, verdicts = list(flags), list(verdicts)
        R = extras.pop("R_um", data.R_um)
        R_err = float(extras.pop("R_err_um", 0.0))
        if not verdicts and not (np.isfinite(a0) and a0 > 0 and np.isfinite(err)):
            verdicts.append("no contact edge found")
        if not verdicts and R is not None:
            r1 = float(first_ring_radius_um(R, data.optics))
            ratio = a0 / r1
            extras["a0_over_r1"] = ratio
            if ratio < RESOLVABLE_MIN:
                verdicts.append(f"a0/r1 = {ratio:.2f} < {RESOLVABLE_MIN}: contact smaller than the first Newton ring")
            elif ratio < MODEL_ONLY_BELOW and not self.model_based:
                flags.append(f"a0/r1 = {ratio:.2f} < {MODEL_ONLY_BELOW}: only the model fit is reliable")
        if verdicts:
            a0, err = 0.0, 0.0
        return EdgeResult(float(a0), float(err), combine_status(flags, verdicts), self.name,
                          None if R is None else float(R), R_err, extras)
