"""The export-format registry: ``dnia export --format`` follows :data:`dnia.export.FORMATS`.

A format registered in the table (here one defined in this test) is exported
end to end through the command line, with only the options the table says it
takes; every registered format's function takes the options the table names.
"""

from __future__ import annotations

import inspect
import os
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.export import FORMATS, ExportFormat
from dnia.export.folder import ExportResult, check_out, staged_folder
from dnia.root import open_root
from tests.loader.derived import copy_root

SAMPLE = Path(__file__).resolve().parents[2] / "dnia" / "sample"

#: What the test format's function was called with.
CALLS: list[dict] = []


def export_ids(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    force: bool = False,
    votes_path: str | os.PathLike | None = None,
    keep_unheard: bool = False,
    jobs: int | None = 1,
    split: str | None = None,
) -> ExportResult:
    """A small format: ``clip_ids.txt``, one clip id a line (the ``split`` option is recorded)."""
    CALLS.append({"force": force, "votes_path": votes_path, "jobs": jobs, "split": split})
    opened = open_root(root)
    outp = check_out(out, Path(opened.path).resolve(), force=force)
    ids = [rec.clip_id for rec in opened.records()]
    result = ExportResult(out=outp, format="ids")
    with staged_folder(outp) as tmp:
        (tmp / "clip_ids.txt").write_text("".join(f"{c}\n" for c in ids), encoding="utf-8")
        result.files.append("clip_ids.txt")
        result.counts["clips"] = len(ids)
    return result


@pytest.fixture
def ids_format(monkeypatch: pytest.MonkeyPatch) -> str:
    """Register the format ``ids`` (this module's :func:`export_ids`) for one test."""
    CALLS.clear()
    entry = ExportFormat(f"{__name__}:export_ids", ("split",), ("clip_ids.txt",))
    monkeypatch.setitem(FORMATS, "ids", entry)
    return "ids"


def test_a_registered_format_exports_through_the_cli(ids_format: str, tmp_path: Path) -> None:
    root = copy_root(SAMPLE, tmp_path / "sample")
    out = tmp_path / "ids"
    args = ["export", str(root), "--format", ids_format, "--out", str(out)]
    # --audio and --modes are options of other formats: not passed to this one.
    res = CliRunner().invoke(main, [*args, "--split", "test", "--audio", "base64", "--modes", "x"])
    assert res.exit_code == 0, res.output
    assert f"wrote ids export to {out.resolve()} (1 files)" in res.stdout
    expected = [rec.clip_id for rec in open_root(root).records()]
    assert (out / "clip_ids.txt").read_text(encoding="utf-8").split() == expected
    assert (out / ".dnia-output.json").is_file(), "the staged folder leaves its marker"
    assert sorted(p.name for p in out.iterdir()) == [".dnia-output.json", "clip_ids.txt"]
    assert CALLS == [{"force": False, "votes_path": None, "jobs": 0, "split": "test"}]
    # An earlier export's folder is replaced with --force; an empty --split is not passed.
    res = CliRunner().invoke(main, [*args, "--force", "--split", ""])
    assert res.exit_code == 0, res.output
    assert CALLS[-1]["force"] is True and CALLS[-1]["split"] is None


def test_an_unregistered_format_is_a_usage_error(tmp_path: Path) -> None:
    res = CliRunner().invoke(
        main, ["export", str(tmp_path), "--format", "ids", "--out", str(tmp_path / "o")]
    )
    assert res.exit_code == 2
    assert "'ids' is not one of" in res.output


@pytest.mark.parametrize("name", list(FORMATS))
def test_every_format_takes_the_options_the_table_names(name: str) -> None:
    params = inspect.signature(FORMATS[name].function()).parameters
    for option in ("force", "votes_path", "jobs", *FORMATS[name].options):
        assert params[option].kind is inspect.Parameter.KEYWORD_ONLY, (name, option)


def test_the_help_lists_every_format() -> None:
    res = CliRunner().invoke(main, ["export", "--help"])
    assert res.exit_code == 0
    for name, fmt in FORMATS.items():
        assert f"{name:<8} {fmt.help[0]}" in res.output


def test_the_help_follows_the_table_when_it_is_shown(
    ids_format: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    shown = CliRunner().invoke(main, ["export", "--help"]).output
    assert f"{ids_format:<8} clip_ids.txt" in shown
    monkeypatch.delitem(FORMATS, ids_format)
    assert (
        f"{ids_format:<8} clip_ids.txt" not in CliRunner().invoke(main, ["export", "--help"]).output
    )
