"""``run_eval``'s settings object: the same call as keywords, and nothing but inputs in the cache key.

``data/results-before-eval-settings.jsonl`` was written by dnia before
:class:`EvalSettings` existed (commit 1228aae: ``baseline:always-B`` on the
embedded sample, the grid's nine text modes without a generator).  Re-run now,
with other settings that change no result (chunk size, progress, cache
folder, given as a settings object or as keywords), it serves every row and
scores nothing: every ``item_sha256`` written before stays valid.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from dnia.eval.run.runner import grid_modes, run_eval
from dnia.eval.run.settings import EvalSettings
from dnia.paths import sample_root

BEFORE = Path(__file__).parent / "data" / "results-before-eval-settings.jsonl"
MODES = [m for m in grid_modes() if not m.needs_model_output and not m.has_audio]


def _folder_with_old_results(tmp_path: Path) -> Path:
    out = tmp_path / "out"
    (out / "results").mkdir(parents=True)
    shutil.copy(
        BEFORE,
        out
        / "results"
        / BEFORE.name.replace("results-before-eval-settings", "baseline-always-B-b8c850d9ff"),
    )
    return out


@pytest.mark.parametrize("how", ["settings", "keywords", "both"])
def test_results_written_before_the_settings_object_are_served_not_rescored(tmp_path, how):
    out = _folder_with_old_results(tmp_path)
    other = {"chunk_size": 3, "progress": False, "cache_dir": tmp_path / "cache"}
    if how == "settings":
        outcome = run_eval(
            sample_root(), "baseline:always-B", MODES, out=out, settings=EvalSettings(**other)
        )
    elif how == "keywords":
        outcome = run_eval(sample_root(), "baseline:always-B", MODES, out=out, **other)
    else:
        outcome = run_eval(
            sample_root(),
            "baseline:always-B",
            MODES,
            out=out,
            settings=EvalSettings(chunk_size=99),
            chunk_size=3,
            progress=False,
        )
    assert outcome.scored == 0
    assert sum(m.cached for m in outcome.modes) == 90
    assert sum(m.stale for m in outcome.modes) == 0


def test_a_setting_that_changes_the_labels_makes_rows_stale(tmp_path):
    """The check above can fail: a setting that changes an input (the clips' labels from
    another votes file) re-scores the rows it touches."""
    out = _folder_with_old_results(tmp_path)
    votes = tmp_path / "votes.csv"
    clip = json.loads(BEFORE.read_text(encoding="utf-8").splitlines()[0])["clip_id"]
    votes.write_text(f"clip_id,annotator,choice\n{clip},ann1,E\n", encoding="utf-8")
    outcome = run_eval(
        sample_root(), "baseline:always-B", MODES, out=out, votes=votes, progress=False
    )
    assert outcome.scored + sum(m.reused for m in outcome.modes) > 0
    assert sum(m.stale for m in outcome.modes) > 0


def test_an_unknown_keyword_names_itself_and_the_known_ones(tmp_path):
    with pytest.raises(TypeError, match=r"limitt.*expected settings among .*limit"):
        run_eval(sample_root(), "baseline:always-B", ["transcript"], out=tmp_path, limitt=2)
