"""``transcribe_root`` on an executor passed in (:func:`dnia.stages.run_stage`'s ``executor=``)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from dnia.store import read_table
from dnia.transcribe import transcribe_root
from tests.transcribe.conftest import Transcribed, writable_copy


def test_an_executor_passed_in_writes_the_table_of_one_process(
    early_prompted: Transcribed, early_release: Path, tmp_path: Path
) -> None:
    root = writable_copy(early_release, tmp_path / "early")
    with ThreadPoolExecutor(max_workers=1) as executor:
        report = transcribe_root(root, executor=executor, jobs=1)
    assert report.exit_code == 0
    assert [o.status for o in report.outcomes] == [o.status for o in early_prompted.report.outcomes]
    got, got_prov = read_table(root / "derived" / "transcripts.parquet", "transcripts")
    want, want_prov = read_table(early_prompted.table, "transcripts")
    assert got.equals(want)
    assert got_prov["request"] == want_prov["request"]
    assert got_prov["audio_sha256"] == want_prov["audio_sha256"]
