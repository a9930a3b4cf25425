"""report.html finds the root's audio whichever folder the run and the report ran from.

The run record kept the root as it was typed (``dnia eval sample ...`` recorded
``sample``), so a report written from another folder looked for the root
there and found none: the page lost its players.  The root is now recorded
absolute.  Variants: the report from a third folder, the report into another
``--out``, and the two folders moved together (the links are relative).
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.eval.run.current import read_record
from tests.safety.conftest import copy_sample


def _links(page: Path) -> dict[str, str | None]:
    """clip id -> the audio link of ``page`` (its embedded JSON)."""
    blob = re.search(
        r'<script type="application/json" id="dnia-data">(.*?)</script>', page.read_text()
    )
    assert blob is not None
    return {c["id"]: c["audio"] for c in json.loads(blob.group(1))["clips"]}


def _resolves(page: Path) -> bool:
    links = _links(page)
    return bool(links) and all(
        v is not None and (page.parent / v).is_file() for v in links.values()
    )


def test_a_relative_root_is_found_from_another_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    work = tmp_path / "work"
    copy_sample(work / "sample", clips=2)
    monkeypatch.chdir(work)
    r = CliRunner().invoke(main, ["eval", "sample", "-m", "baseline:keyword", "-o", "out"])
    assert r.exit_code == 0, r.output
    record = read_record(work / "out")
    assert record is not None
    assert Path(record["runs"][record["latest"]]["root"]) == (work / "sample").resolve()
    assert _resolves(work / "out" / "report" / "report.html")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    r = CliRunner().invoke(main, ["eval", "report", str(work / "out"), "--no-plots"])
    assert r.exit_code == 0 and not r.stderr, r.output
    assert _resolves(work / "out" / "report" / "report.html")
    r = CliRunner().invoke(
        main, ["eval", "report", str(work / "out"), "--no-plots", "-o", "deep/er/rep"]
    )
    assert r.exit_code == 0 and not r.stderr, r.output
    assert _resolves(elsewhere / "deep" / "er" / "rep" / "report.html")
    # both moved together: the written page's relative links still hold
    monkeypatch.chdir(tmp_path)
    shutil.move(str(work), str(tmp_path / "moved"))
    assert _resolves(tmp_path / "moved" / "out" / "report" / "report.html")
