"""``report.html``: one self-contained page with the numbers, the figures and the QA overlays.

Summary figures are embedded as base64 PNGs; QA overlays are embedded too until a size
budget is reached, after which they are linked relatively (``figures/overlays/...``)
so that a batch of hundreds of fields does not make a page of hundreds of MB. No
external asset (script, font, style sheet) is referenced.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Any

__all__ = ["write_html"]

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1100px;color:#222;padding:0 1em}
h1{font-size:1.5em}h2{font-size:1.2em;border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}td,th{border:1px solid #ccc;padding:.25em .6em;text-align:left;vertical-align:top}
th{background:#f3f3f3}.bad{color:#b00020}.warn{color:#a05a00}.ok{color:#1b7a1b}.mono{font-family:ui-monospace,monospace;font-size:.85em}
img{max-width:100%;border:1px solid #ddd}figure{margin:1em 0}.grid{display:flex;flex-wrap:wrap;gap:1em}.grid figure{width:48%}
.truth{background:#fff7d6;padding:.4em .8em;border-left:4px solid #e0b000}
"""


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "&mdash;"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x, digits) for x in v) + "]"
    return html.escape(str(v))


def _img(path: Path, rel: str, embed: bool, alt: str) -> str:
    if embed:
        data = base64.b64encode(path.read_bytes()).decode("ascii")
        return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'
    return f'<img alt="{html.escape(alt)}" src="{html.escape(rel)}">'


def _table(rows: list[dict[str, Any]], cols: list[tuple[str, str]]) -> str:
    head = "".join(f"<th>{html.escape(t)}</th>" for _, t in cols)
    body = []
    for r in rows:
        cells = []
        for key, _ in cols:
            v = r.get(key)
            cls = ""
            if key in ("status", "verdict"):
                cls = ' class="ok"' if v == "ok" else (' class="warn"' if v in ("empty", "warning") else ' class="bad"')
            cells.append(f"<td{cls}>{_fmt(v)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def write_html(report: dict[str, Any], out_dir: Path, path: Path, *, embed_budget_bytes: int = 20_000_000) -> None:
    """Write ``report.html`` for a batch report (atomically).

    Parameters
    ----------
    report : dict
        The content of ``report.json``.
    out_dir : Path
        The results folder (figure paths in the report are relative to it).
    path : Path
        Output file.
    embed_budget_bytes : int
        Total PNG bytes embedded; further overlays are linked relatively.
    """
    from katimage.imageio import atomic_write

    budget = embed_budget_bytes
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>katimage report: {html.escape(report.get('title') or '')}</title>",
             f"<style>{_CSS}</style></head><body>"]
    parts.append(f"<h1>Kinetic Adhesion Test: {html.escape(report.get('title') or report.get('folder', ''))}</h1>")
    mats = report["materials"]
    parts.append(
        f"<p>{html.escape(mats['particle']['name'])} particles on {html.escape(mats['substrate']['name'])}: "
        f"K = {_fmt(mats['K_Pa'])} Pa (Eq. 4). Status: <b class='{'ok' if report['exit_code'] == 0 else 'bad'}'>"
        f"{html.escape(report['status'])}</b>.</p>"
    )
    parts.append("<h2>Adhesive energy</h2>")
    rows = [{**r, "estimator": r["estimator"] + ("" if r.get("primary") else " (compare)")} for r in report["impacts"]]
    parts.append(_table(rows, [
        ("name", "impact"), ("velocity_m_s", "v [m/s]"), ("estimator", "estimator"), ("status", "status"),
        ("d_c_um", "d_C [um]"), ("d_c_interval_um", "d_C interval [um]"), ("gamma_J_m2", "Gamma [J/m2]"),
        ("gamma_interval_J_m2", "Gamma interval [J/m2]"), ("interval_open", "open side"), ("reason", "notes"),
    ]))
    truth = report.get("synthetic_truth")
    if truth:
        parts.append(f"<p class='truth'>Synthetic truth (truth.json of a generated scene, not a measurement): "
                     f"Gamma = {_fmt(truth.get('gamma_J_m2'))} J/m2"
                     + "".join(f"; impact {html.escape(str(t.get('name')))}: d_C = {_fmt(t.get('d_c_um'))} um"
                               for t in truth.get("impacts", []) if t.get("d_c_um") is not None) + "</p>")
    from katimage.batch.consistency import html_section

    parts.append(html_section(report))
    ricm = report.get("ricm")
    if ricm:
        parts.append("<h2>RICM contacts (Eq. 14)</h2>")
        parts.append(_table([ricm], [("n", "n"), ("gamma_mean_J_m2", "Gamma mean [J/m2]"), ("gamma_sd_J_m2", "sd [J/m2]"),
                                     ("gamma_median_J_m2", "median [J/m2]"), ("status", "status"), ("reason", "notes")]))
    figs = report.get("figures", {})
    summary = [(k, v) for k, v in figs.items() if k != "overlays"]
    if summary:
        parts.append("<h2>Figures</h2><div class='grid'>")
        for key, rel in summary:
            p = out_dir / rel
            if p.is_file():
                parts.append(f"<figure>{_img(p, rel, True, key)}<figcaption>{html.escape(key)}</figcaption></figure>")
                budget -= p.stat().st_size
        parts.append("</div>")
    parts.append("<h2>Counts and exclusions</h2>")
    def _limit(v):
        lim = (v.get("psd") or {}).get("lower_limit") or {}
        lo, share = lim.get("lower_limit_um"), lim.get("share_below")
        rule = lim.get("min_px_per_d")
        return {"limit": (f"{rule:g} px/d = {lo[0]:.4g} um" if rule and lo else None),
                "below": (f"{100 * share:.1f} %" if share is not None else None)}

    parts.append(_table(
        [{"set": k, **v, **_limit(v)} for k, v in report["counts"]["sets"].items()],
        [("set", "set"), ("images", "images"), ("frames", "fields"), ("area_mm2", "area [mm2]"), ("particles", "particles"),
         ("accepted", "accepted"), ("unresolved", "unresolved"), ("edge", "edge"), ("limit", "lower size limit"),
         ("below", "share below it")],
    ))
    parts.append("<h2>Images</h2>")
    parts.append(_table(report["images"], [("path", "file"), ("set", "set"), ("status", "status"), ("verdict", "verdict"),
                                           ("n_particles", "particles"), ("reason", "reason / warnings")]))
    lines = [(im["path"], f) for im in report["images"] for f in im.get("findings") or []]
    lines += [(f"impact {r['name']}", f) for r in report["impacts"] if r.get("primary") for f in r.get("findings") or []]
    if lines:
        from katimage.verdict import from_dict

        parts.append("<h2>Verdicts</h2><ul>" + "".join(
            f"<li class='{'bad' if f['severity'] == 'refused' else 'warn'}'><b>{html.escape(where)}</b>: "
            f"{html.escape(from_dict(f).line())}</li>" for where, f in lines) + "</ul>")
    if report.get("warnings"):
        parts.append("<h2>Warnings</h2><ul>" + "".join(f"<li class='warn'>{html.escape(w)}</li>" for w in report["warnings"]) + "</ul>")
    overlays = figs.get("overlays", {})
    if overlays:
        parts.append("<h2>QA overlays</h2><p>Contours: <span style='color:#1ad933'>accepted</span>, "
                     "<span style='color:#ff9900'>unresolved</span> (too few px per diameter), "
                     "<span style='color:#f21ad9'>edge</span> (touching the border).</p><div class='grid'>")
        for name, rel in overlays.items():
            p = out_dir / rel
            if not p.is_file():
                continue
            size = p.stat().st_size
            embed = size <= budget
            budget -= size if embed else 0
            parts.append(f"<figure>{_img(p, rel, embed, name)}<figcaption>{html.escape(name)}</figcaption></figure>")
        parts.append("</div>")
    prov = report["provenance"]
    parts.append("<h2>Provenance</h2><p>" + ", ".join(f"{html.escape(k)} {html.escape(str(v))}" for k, v in prov["versions"].items())
                 + f"</p><pre class='mono'>{html.escape(prov.get('config_toml', ''))}</pre>")
    run = report.get("run", {})
    parts.append(f"<p class='mono'>run: {html.escape(', '.join(f'{k} = {v}' for k, v in run.items()))}</p>")
    parts.append("</body></html>\n")
    # a file name that is not valid UTF-8 shows as backslash escapes; the page stays UTF-8
    with atomic_write(path, "w", encoding="utf-8", errors="backslashreplace") as fh:
        fh.write("".join(parts))
