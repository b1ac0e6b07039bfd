"""Building blocks of the reproduction report (``report.md``).

Each part of ``tdeadrc reproduce`` returns a :class:`ReportPart`; the parts are joined in
order into ``report.md``, their records appended to ``results.json``.  Analysis modules
contribute parts through the functions named in :data:`tdeadrc.paper.reproduce.REPORT_EXTENSIONS`
(signature ``fn(out_dir: Path, progress: Callable[[str], None]) -> ReportPart``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence


@dataclass
class ReportPart:
    """One section of the report.

    Attributes
    ----------
    title : str
        Section heading (without ``#``).
    markdown : str
        Section body; figures are referenced relative to the output folder.
    records : list of dict
        Extra records for ``results.json``.
    files : list of Path
        Files the part wrote (figures, CSV), for the summary.
    """

    title: str
    markdown: str
    records: list[dict[str, Any]] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)


def fmt(v: float | None, digits: int = 4) -> str:
    """A number for a table cell; ``–`` for missing."""
    if v is None:
        return "–"
    if isinstance(v, str):
        return v
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        return f"{v:.3e}"
    return f"{v:.{digits}f}"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub-flavoured Markdown table."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join(str(c) for c in r) + " |")
    return "\n".join(out)
