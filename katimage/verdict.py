"""One vocabulary for verdicts: status, reason code, message, fix.

Every result katimage reports (an image measured, a d_C detection, an RICM contact summary,
a batch) carries a ``status`` and a list of :class:`Finding`. A finding is one thing that was
seen (``code``, a stable machine-readable reason; ``message``, what was seen, with the
measured figure) and what to do about it (``fix``). The status of a result is the worst
severity among its findings:

``ok``
    nothing found; the number can be used as it is.
``warning``
    a number is reported, but something seen in the data limits how far it can be trusted;
    the message says what and the fix says how to remove the doubt.
``refused``
    the data do not support a number; none is reported (a verdict, not a failure of the
    software).

The CLI, the JSON outputs, the HTML report and napari all render findings with
:func:`Finding.line` and :func:`as_dict`, so a verdict reads the same everywhere.

Examples
--------
>>> from katimage.verdict import Finding, worst_status
>>> f = Finding("warning", "specks", "62 % of the objects are below 10 px per diameter",
...             "check the threshold, or image at a higher magnification")
>>> f.line()
'warning [specks]: 62 % of the objects are below 10 px per diameter; fix: check the threshold, or image at a higher magnification'
>>> worst_status([f])
'warning'
>>> worst_status([])
'ok'
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Iterable, Mapping

__all__ = ["STATUS_ORDER", "Finding", "worst_status", "as_dict", "from_dict", "summary_line"]

#: Statuses from best to worst.
STATUS_ORDER = ("ok", "warning", "refused")


@dataclass(frozen=True)
class Finding:
    """One verdict: what was seen, how bad it is, and what to do.

    Parameters
    ----------
    severity : {"warning", "refused"}
        ``"warning"``: a number is still reported; ``"refused"``: no number is reported.
    code : str
        Stable reason code (``snake_case``), e.g. ``"specks"``, ``"polarity_weak"``.
    message : str
        What was seen, with the measured figure that triggered it (one line).
    fix : str
        What the user can do about it (one line). May be empty when nothing can be done.
    """

    severity: str
    code: str
    message: str
    fix: str = ""

    def __post_init__(self):
        if self.severity not in STATUS_ORDER[1:]:
            raise ValueError(f"Finding severity {self.severity!r} must be one of {STATUS_ORDER[1:]}")
        if not self.code or not self.code.replace("_", "").isalnum():
            raise ValueError(f"Finding code {self.code!r} must be a non-empty snake_case word")

    def line(self) -> str:
        """The one-line rendering used by the CLI, the report and napari."""
        tail = f"; fix: {self.fix}" if self.fix else ""
        return f"{self.severity} [{self.code}]: {self.message}{tail}"


def worst_status(findings: Iterable[Finding]) -> str:
    """``"ok"``, ``"warning"`` or ``"refused"``: the worst severity among ``findings``."""
    rank = 0
    for f in findings:
        rank = max(rank, STATUS_ORDER.index(f.severity))
    return STATUS_ORDER[rank]


def as_dict(finding: Finding) -> dict:
    """JSON form: ``{"severity", "code", "message", "fix"}``."""
    return asdict(finding)


def from_dict(d: Mapping) -> Finding:
    """Inverse of :func:`as_dict` (for cached results and report.json)."""
    return Finding(str(d["severity"]), str(d["code"]), str(d["message"]), str(d.get("fix", "")))


def summary_line(name: str, findings: Iterable[Finding]) -> str:
    """``"NAME: ok"`` or ``"NAME: warning (specks, polarity_weak)"``: one line per result."""
    findings = list(findings)
    status = worst_status(findings)
    if status == "ok":
        return f"{name}: ok"
    return f"{name}: {status} ({', '.join(f.code for f in findings)})"
