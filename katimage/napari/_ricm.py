"""Logic of the RICM widget, without Qt: contact ellipses for a Shapes layer, picking a
contact, accept/reject, and the summary of the accepted contacts.

Contacts are measured by :func:`katimage.ricm.measure.measure_contacts` -- the function
behind ``katimage contact`` -- so the widget's a0, R and Gamma (Eq. 14) are the batch's.
"""

from __future__ import annotations

import numpy as np

from katimage.table import Table

__all__ = ["accepted_default", "contact_ellipses", "nearest_contact", "summary_text", "with_accepted"]


def contact_ellipses(table: Table, px_um: float) -> list[np.ndarray]:
    """napari ellipses (4 corners of the bounding box, data coordinates in px) of the
    contact edges, for a Shapes layer with ``scale = (px_um, px_um)``.

    The table's centres follow the ImageJ convention ``y_um = (row + 0.5) px_um``, napari
    draws pixel ``row`` centred on data coordinate ``row``: the centre is
    ``y_um / px_um - 0.5``. The radius is ``a0_um / px_um`` (a contact without a0 gets
    a one-pixel marker).

    Returns
    -------
    list of (4, 2) ndarray
        ``[[y0, x0], [y0, x1], [y1, x1], [y1, x0]]`` per contact.
    """
    out = []
    for y, x, a0 in zip(table["y_um"], table["x_um"], table["a0_um"]):
        cy, cx = float(y) / px_um - 0.5, float(x) / px_um - 0.5
        r = max(float(a0) / px_um, 1.0)
        out.append(np.array([[cy - r, cx - r], [cy - r, cx + r], [cy + r, cx + r], [cy + r, cx - r]]))
    return out


def accepted_default(table: Table) -> np.ndarray:
    """Contacts accepted before any hand edit: those with a number (status ok or flagged)."""
    status = np.asarray(table["status"]).astype(str)
    return ~np.char.startswith(status, "not resolvable")


def with_accepted(table: Table, accepted: np.ndarray) -> Table:
    """The contact table with the ``accepted`` column (the user's accept/reject)."""
    return table.with_column("accepted", np.asarray(accepted, dtype=bool))


def nearest_contact(table: Table, y_um: float, x_um: float) -> int | None:
    """Row of the contact whose centre is nearest to ``(y_um, x_um)`` (None if no contacts)."""
    if not len(table):
        return None
    d = np.hypot(np.asarray(table["y_um"]) - y_um, np.asarray(table["x_um"]) - x_um)
    return int(np.argmin(d))


def summary_text(table: Table, accepted: np.ndarray) -> str:
    """Gamma (Eq. 14) over the accepted contacts: mean, sd, median, n and the 95 % interval."""
    from katimage.ricm.measure import summarize

    acc = np.asarray(accepted, dtype=bool)
    if not acc.any():
        return f"{len(table)} contacts, none accepted"
    s = summarize(table.filter(acc), include_flagged=True)
    return (f"{len(table)} contacts, {int(acc.sum())} accepted: Gamma = {s['mean']:.4g} +- {s['sd']:.3g} J/m2 "
            f"(median {s['median']:.4g}, n = {s['n']}, 95 % CI of the mean [{s['ci_low']:.4g}, {s['ci_high']:.4g}])")
