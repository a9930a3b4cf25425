"""A rotation of the options is an input of its item: never served for another, never
changing the rows of the paper's order.

The class of bug: a result scored under one order of the options read as the
result of another order (or of the plain prompt), or the plain rows' cache
keys moved by the new input, so a folder written before ``--permute`` is
scored again.  Variants beyond the issue's example (``always-A`` under
``cyclic``): a scorer whose answer depends on the clip and mode
(``baseline:random``, whose scores the runner copies only within one item)
under ``all`` after ``cyclic`` into the same folder, and a folder of rows
written by dnia before ``--permute`` existed.
"""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path

import pytest

from dnia.eval.permutation import by_option
from dnia.eval.results import item_sha256, read_rows, results_files
from dnia.eval.run.runner import grid_modes, run_eval
from dnia.paths import sample_root
from dnia.prompting.rotations import IDENTITY, position_of, rotations

BEFORE = Path(__file__).parents[1] / "eval" / "data" / "results-before-eval-settings.jsonl"


def test_every_row_is_mapped_back_through_its_own_rotation(tmp_path: Path) -> None:
    out = tmp_path / "out"
    modes = "transcript,cues-noreason"
    opts = {"scorer_options": {"seed": 3}}
    run_eval(sample_root(), "baseline:random", modes, out=out, permute="cyclic", **opts)
    every = run_eval(sample_root(), "baseline:random", modes, out=out, permute="all", **opts)
    assert every.scored == 2 * 10 * 4  # only the paper's order is shared with cyclic
    rows = [r for p in results_files(out) for r in read_rows(p)]
    assert Counter(r.get("rotation") or IDENTITY for r in rows) == {
        **dict.fromkeys(rotations("cyclic")[1:], 20),
        **dict.fromkeys(rotations("all")[1:], 20),
        IDENTITY: 20,
    }
    shown_letter: dict[tuple[str, str], set[int]] = {}
    for r in rows:
        rot = r.get("rotation") or IDENTITY
        assert r["rho"] == pytest.approx(by_option(r["logprobs"], rot).tolist(), abs=1e-12)
        shown = position_of(r["pick"], rot)
        assert r["logprobs"].index(max(r["logprobs"])) == shown
        shown_letter.setdefault((r["clip_id"], r["mode"]), set()).add(shown)
    # the random letter depends on the clip and mode only: the same position in every order
    assert all(len(v) == 1 for v in shown_letter.values())


def test_rows_written_before_permute_keep_their_keys(tmp_path: Path) -> None:
    out = tmp_path / "out"
    (out / "results").mkdir(parents=True)
    name = BEFORE.name.replace("results-before-eval-settings", "baseline-always-B-b8c850d9ff")
    shutil.copy(BEFORE, out / "results" / name)
    old = read_rows(out / "results" / name)
    assert all("rotation" not in r for r in old)
    modes = [m for m in grid_modes() if not m.needs_model_output and not m.has_audio]
    outcome = run_eval(sample_root(), "baseline:always-B", modes, out=out, permute="cyclic")
    assert sum(m.cached for m in outcome.modes) == 90 and outcome.scored == 270
    new = read_rows(out / "results" / name)
    assert new[:90] == old
    # a rotation changes the key, its absence does not
    row = dict(old[0])
    assert item_sha256(row) == item_sha256({**row, "rotation": ""})
    assert item_sha256(row) != item_sha256({**row, "rotation": "BCDAE"})
