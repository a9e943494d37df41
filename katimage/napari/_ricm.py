"""Logic of the RICM widget, without Qt: contact edges for a Vectors layer, picking a
contact, accept/reject, and the summary of the accepted contacts.

Contacts are measured by :func:`katimage.ricm.measure.measure_contacts` -- the function
behind ``katimage contact`` -- so the widget's a0, R and Gamma (Eq. 14) are the batch's.
"""

from __future__ import annotations

import numpy as np

from katimage.table import Table

__all__ = ["OUTLINE_SEGMENTS", "accepted_default", "contact_outlines", "nearest_contact", "summary_text", "with_accepted"]


#: Straight segments of a drawn contact edge (a 64-gon: within 0.12 % of the circle).
OUTLINE_SEGMENTS = 64


def contact_outlines(table: Table, px_um: float, n_segments: int = OUTLINE_SEGMENTS) -> np.ndarray:
    """The contact edges as napari vectors (a closed polygon of ``n_segments`` straight
    segments per contact, data coordinates in px) for a Vectors layer with
    ``scale = (px_um, px_um)``.

    The table's centres follow the ImageJ convention ``y_um = (row + 0.5) px_um``, napari
    draws pixel ``row`` centred on data coordinate ``row``: the centre is
    ``y_um / px_um - 0.5``. The radius is ``a0_um / px_um`` (a contact without a0 gets a
    one-pixel marker). The vertices lie on the circle.

    Returns
    -------
    (n_contacts, n_segments, 2, 2) ndarray
        ``[start, step]`` of each segment, each ``(row, col)``.
    """
    y = np.asarray(table["y_um"], float) / px_um - 0.5
    x = np.asarray(table["x_um"], float) / px_um - 0.5
    r = np.maximum(np.asarray(table["a0_um"], float) / px_um, 1.0)
    t = 2 * np.pi * np.arange(n_segments + 1) / n_segments
    vy = y[:, None] + r[:, None] * np.sin(t)[None]
    vx = x[:, None] + r[:, None] * np.cos(t)[None]
    out = np.empty((len(y), n_segments, 2, 2))
    out[:, :, 0, 0], out[:, :, 0, 1] = vy[:, :-1], vx[:, :-1]
    out[:, :, 1, 0], out[:, :, 1, 1] = np.diff(vy, axis=1), np.diff(vx, axis=1)
    return out


def accepted_default(table: Table) -> np.ndarray:
    """Contacts accepted before any hand edit: status ``ok`` only (a flagged contact can be
    accepted by hand, a not resolvable one cannot)."""
    return np.asarray(table["status"]).astype(str) == "ok"


def with_accepted(table: Table, accepted: np.ndarray) -> Table:
    """The contact table with the ``accepted`` column (the user's accept/reject)."""
    return table.with_column("accepted", np.asarray(accepted, dtype=bool))


def nearest_contact(table: Table, y_um: float, x_um: float) -> int | None:
    """Row of the contact whose centre is nearest to ``(y_um, x_um)`` (None if no contacts)."""
    if not len(table):
        return None
    d = np.hypot(np.asarray(table["y_um"]) - y_um, np.asarray(table["x_um"]) - x_um)
    return int(np.argmin(d))


def _reasons(codes: dict[str, int]) -> str:
    """``{reason code: count}`` (``katimage.ricm.measure.summarize``) in words."""
    from katimage.ricm.measure import REASON_CODES

    words = dict(REASON_CODES)
    return ", ".join(f"{n} {words.get(code, code)}" for code, n in sorted(codes.items(), key=lambda kv: (-kv[1], kv[0])))


def summary_text(table: Table, accepted: np.ndarray) -> str:
    """Gamma (Eq. 14) over the accepted contacts only (:func:`katimage.ricm.measure.summary_line`),
    and how many contacts were flagged or not resolvable, and why.

    The verdict is the batch's (:func:`katimage.ricm.measure.summarize` of the whole
    table, flagged contacts excluded): when it refuses (no contact, or an image that
    does not look like RICM), no Gamma is given, whatever was accepted. Otherwise Gamma
    is over the accepted contacts: the ``ok`` ones, minus those rejected by hand, plus
    the flagged ones accepted by hand (said so). With no accepted contact the summary is
    a verdict, not a number.
    """
    from katimage.ricm.measure import summarize, summary_line

    acc = np.asarray(accepted, dtype=bool)
    whole = summarize(table)
    parts = [f"{whole['n_total']} contact{'' if whole['n_total'] == 1 else 's'}: {whole['n_ok']} ok"]
    if whole["n_flagged"]:
        parts.append(f"{whole['n_flagged']} flagged ({_reasons(whole['flag_reasons'])})")
    if whole["n_not_resolvable"]:
        parts.append(f"{whole['n_not_resolvable']} not resolvable ({_reasons(whole['not_resolvable_reasons'])})")
    head = ", ".join(parts)
    refusal = [f["message"] for f in whole["findings"]
               if f["severity"] == "refused" and f["code"] != "no_accepted_contacts"]
    if refusal:
        return f"{head}.\nNo Gamma reported: {'; '.join(refusal)}."
    if not acc.any():
        why = "flagged contacts are excluded; accept one by hand only if its profile convinces you" \
            if whole["n_flagged"] else "no contact could be measured"
        return f"{head}.\nNo accepted contact: no Gamma reported ({why})."
    status = np.asarray(table["status"]).astype(str)
    by_hand = int(np.sum(acc & (status != "ok")))
    hand = f", {by_hand} of them flagged and accepted by hand" if by_hand else ""
    # the accepted contacts, and only they: a flagged one is in the set only when accepted by hand
    s = summarize(table.filter(acc), include_flagged=by_hand > 0)
    return (f"{head}.\n{int(acc.sum())} accepted{hand}: {summary_line(s)}; flagged contacts are excluded unless "
            "accepted by hand")
