"""The last steps of a root laid out: its manifest written and the root validated."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dnia.root import open_root


def finish_root(root: str | Path, *, jobs: int | None = None) -> tuple[Any, int | None]:
    """Write ``ROOT/data_manifest.csv`` and validate the root.

    The manifest is written only when the annotation parses without a
    problem (the validation report lists the problems otherwise).

    Returns
    -------
    (report, clips)
        The :class:`dnia.findings.Report` of :func:`dnia.validate.validate_root`
        and the number of manifest rows written (``None`` when none was).
    """
    from dnia import manifest  # deferred: numpy, pyarrow, soundfile via dnia.manifest
    from dnia.validate import validate_root  # deferred: numpy, pyarrow via dnia.validate

    r = open_root(root)
    parsed = r.parse()
    written = None
    if not parsed.problems:
        rows = manifest.build(r, parsed.records, jobs=jobs)
        manifest.write(r.manifest_path, rows)
        written = len(rows)
    report = validate_root(r.path, jobs=jobs)
    return report, written
