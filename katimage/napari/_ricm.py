"""Logic of the RICM widget, without Qt: contact ellipses for a Shapes layer, picking a
contact, accept/reject, and the summary of the accepted contacts.

Contacts are measured by :func:`katimage.ricm.measure.measure_contacts` -- the function
behind ``katimage contact`` -- so the widget's a0, R and Gamma (Eq. 14) are the batch's.
"""

from __future__ import annotations

import re
from collections import Counter

import numpy as np

from katimage.table import Table

__all__ = ["accepted_default", "contact_ellipses", "nearest_contact", "reason_counts", "summary_text",
           "with_accepted"]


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
    """Contacts accepted before any hand edit: status ``ok`` only (a flagged contact can be
    accepted by hand, a not resolvable one cannot)."""
    return np.asarray(table["status"]).astype(str) == "ok"


def reason_counts(table: Table, prefix: str = "flagged") -> dict[str, int]:
    """``{reason: number of contacts}`` from the ``status`` column (``"flagged: a; b"``).

    Figures in parentheses are dropped, so "window cut by the image border (83% inside)"
    and "(71% inside)" count as one reason. Ordered by count, then name.
    """
    counts: Counter = Counter()
    head = prefix + ":"
    for status in np.asarray(table["status"]).astype(str):
        if status.startswith(head):
            for reason in status[len(head):].split(";"):
                reason = re.sub(r"\s*\([^)]*\)", "", reason).strip()
                if reason:
                    counts[reason] += 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def with_accepted(table: Table, accepted: np.ndarray) -> Table:
    """The contact table with the ``accepted`` column (the user's accept/reject)."""
    return table.with_column("accepted", np.asarray(accepted, dtype=bool))


def nearest_contact(table: Table, y_um: float, x_um: float) -> int | None:
    """Row of the contact whose centre is nearest to ``(y_um, x_um)`` (None if no contacts)."""
    if not len(table):
        return None
    d = np.hypot(np.asarray(table["y_um"]) - y_um, np.asarray(table["x_um"]) - x_um)
    return int(np.argmin(d))


def _reasons(counts: dict[str, int]) -> str:
    return ", ".join(f"{n} {r}" for r, n in counts.items())


def summary_text(table: Table, accepted: np.ndarray) -> str:
    """Gamma (Eq. 14) over the accepted contacts only (mean, sd, median, n, 95 % interval),
    and how many contacts were flagged or not resolvable, and why.

    Flagged and not resolvable counts come from the table's ``status`` column; with no
    accepted contact the summary is a verdict, not a number.
    """
    from katimage.ricm.measure import summarize

    acc = np.asarray(accepted, dtype=bool)
    status = np.asarray(table["status"]).astype(str)
    flagged = np.char.startswith(status, "flagged")
    unres = np.char.startswith(status, "not resolvable")
    parts = [f"{len(table)} contacts: {int(np.sum(status == 'ok'))} ok"]
    if flagged.any():
        parts.append(f"{int(flagged.sum())} flagged ({_reasons(reason_counts(table, 'flagged'))})")
    if unres.any():
        parts.append(f"{int(unres.sum())} not resolvable ({_reasons(reason_counts(table, 'not resolvable'))})")
    head = ", ".join(parts)
    if not acc.any():
        why = "flagged contacts are excluded; accept one by hand only if its profile convinces you" if flagged.any() \
            else "no contact could be measured"
        return f"{head}.\nNo accepted contact: no Gamma reported ({why})."
    by_hand = int(np.sum(acc & flagged))
    hand = f", {by_hand} of them flagged and accepted by hand" if by_hand else ""
    s = summarize(table.filter(acc), include_flagged=True)
    return (f"{head}.\n{int(acc.sum())} accepted{hand}: Gamma = {s['mean']:.4g} +- {s['sd']:.3g} J/m2 "
            f"(median {s['median']:.4g} J/m2, n = {s['n']}, 95 % CI of the mean [{s['ci_low']:.4g}, "
            f"{s['ci_high']:.4g}] J/m2); flagged contacts are excluded unless accepted by hand")
