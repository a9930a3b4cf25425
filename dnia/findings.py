"""Findings: what a check found, collected before anything is reported.

The JSON report of ``dnia validate --json`` (and of other checking commands)
has the shape::

    {"ok": bool,
     "findings": [{"severity": "error"|"warning", "check": str,
                   "clip_id": str|null, "file": str|null, "row": int|null,
                   "message": str}],
     "summary": {...}}
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from dnia.errors import EXIT_FINDINGS, EXIT_OK
from dnia.fsutil import atomic_write_text

ERROR = "error"
WARNING = "warning"


@dataclass(frozen=True)
class Finding:
    """One problem found by a check."""

    severity: str
    check: str
    message: str
    clip_id: str | None = None
    file: str | None = None
    row: int | None = None

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        return {k: d[k] for k in ("severity", "check", "clip_id", "file", "row", "message")}

    def line(self) -> str:
        """One line: ``error   audio.missing  LU_004  audio/LU_004.wav: ...``."""
        where = self.clip_id or "-"
        return f"{self.severity:<7} {self.check:<22} {where:<10} {self.message}"


@dataclass
class Report:
    """All findings of one run and a summary; ``ok`` when there is no error
    (and, under ``strict``, no warning)."""

    findings: list[Finding] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    strict: bool = False

    def add(self, severity: str, check: str, message: str, **where: Any) -> None:
        self.findings.append(Finding(severity, check, message, **where))

    def error(self, check: str, message: str, **where: Any) -> None:
        self.add(ERROR, check, message, **where)

    def warning(self, check: str, message: str, **where: Any) -> None:
        self.add(WARNING, check, message, **where)

    @property
    def errors(self) -> list[Finding]:
        return [f for f in self.findings if f.severity == ERROR]

    @property
    def warnings(self) -> list[Finding]:
        return [f for f in self.findings if f.severity == WARNING]

    @property
    def ok(self) -> bool:
        return not self.errors and not (self.strict and self.warnings)

    @property
    def exit_code(self) -> int:
        return EXIT_OK if self.ok else EXIT_FINDINGS

    def by_check(self) -> dict[str, int]:
        return dict(sorted(Counter(f.check for f in self.findings).items()))

    def to_dict(self) -> dict[str, Any]:
        summary = dict(self.summary)
        summary.setdefault("errors", len(self.errors))
        summary.setdefault("warnings", len(self.warnings))
        summary.setdefault("by_check", self.by_check())
        return {"ok": self.ok, "findings": [f.to_dict() for f in self.findings], "summary": summary}

    def write_json(self, path: str | Path) -> None:
        """Write the JSON report atomically."""
        atomic_write_text(path, json.dumps(self.to_dict(), indent=2, ensure_ascii=False) + "\n")

    def render(self, *, limit: int | None = None) -> str:
        """A readable table of findings, then the summary."""
        lines = []
        shown = self.findings if limit is None else self.findings[:limit]
        if shown:
            lines.append(f"{'severity':<7} {'check':<22} {'clip':<10} message")
            lines.extend(f.line() for f in shown)
            if limit is not None and len(self.findings) > limit:
                lines.append(f"... and {len(self.findings) - limit} more (use --json for all)")
        else:
            lines.append("no findings")
        return "\n".join(lines)
