"""``--cue-wording``: the loudness line as the paper prints it, or naming the direction.

The cue root's clips all have a loudness *increase* at 7 s (0.10 -> 0.14).
The paper writes "Large loudness decrease" for the largest absolute change
whichever way it went, so by default the prompts say "decrease"; with
``--cue-wording directional`` they say "increase", the modes are named
``...+wording=directional``, and one output folder holds both side by side.
"""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.eval.results import read_rows, results_files
from dnia.prompting.cue_texts import load_cue_texts, threshold_cue_texts
from dnia.prompting.modes import ModeError, parse_mode
from dnia.prompting.prompts import build_prompts
from dnia.root import open_root
from tests.eval.cue_root import TEXTS, make_cue_root
from tests.eval.tiny_models import build_long_tiny


def invoke(*args: str):
    return CliRunner().invoke(main, ["eval", *args], catch_exceptions=False)


def rows_of(out) -> list[dict]:
    return [r for p in results_files(out) for r in read_rows(p)]


def test_mode_names_carry_the_wording():
    m = parse_mode("cues-noreason[loudness]{l=0.05,p=300}+attack=rule+wording=directional")
    assert m.wording == "directional" and m.attack == "rule" and m.thresholds == (0.05, 300.0)
    assert parse_mode(m.name) == m
    assert m.clean().name == "cues-noreason[loudness]{l=0.05,p=300}+wording=directional"
    assert parse_mode("cues+wording=paper").name == "cues"
    assert parse_mode("transcript").with_wording("directional").name == "transcript"
    with pytest.raises(ModeError, match="cue wording applies only"):
        parse_mode("transcript+wording=directional")
    with pytest.raises(ModeError, match="unknown wording"):
        parse_mode("cues+wording=loud")


def test_the_prompts_say_decrease_by_default_and_increase_when_directional(tmp_path):
    root = make_cue_root(tmp_path / "root")
    r = open_root(root)
    records = r.records()
    modes = [parse_mode("cues-noreason")]
    paper = load_cue_texts(r, records, modes, wording="paper")
    directional = load_cue_texts(r, records, modes, wording="directional")
    for cid in TEXTS:
        assert paper[cid].splitlines()[0] == "Large loudness decrease: at time = 7.000 second"
        assert directional[cid].splitlines()[0] == "Large loudness increase: at time = 7.000 second"
        assert paper[cid].splitlines()[1:] == directional[cid].splitlines()[1:]
    # The threshold study rewrites the loudness line in the wording it is given.
    low = threshold_cue_texts(r, records, directional, (0.03, 300.0), "directional")
    assert low == directional
    assert threshold_cue_texts(r, records, directional, (0.03, 300.0)) == paper
    prompt = build_prompts(records[:1], modes, cue_texts=directional)[0].prompt
    assert "Large loudness increase: at time = 7.000 second" in prompt


def test_two_runs_into_one_folder_report_both_wordings(tmp_path):
    root = make_cue_root(tmp_path / "root")
    out = tmp_path / "out"
    modes = "transcript,cues-noreason,cues-noreason{l=0.05,p=300},cues-noreason+attack=rule"
    first = invoke(str(root), "-m", "baseline:keyword", "--modes", modes, "-o", str(out))
    assert first.exit_code == 0, first.output
    second = invoke(
        str(root), "-m", "baseline:keyword", "--modes", modes, "-o", str(out),
        "--cue-wording", "directional",
    )  # fmt: skip
    assert second.exit_code == 0, second.output
    assert "cues-noreason+wording=directional" in second.output
    rows = rows_of(out)
    hashes = {(r["mode"], r["clip_id"]): r["prompt_sha256"] for r in rows}
    for cid in TEXTS:
        # Another wording is another prompt: scored, never served from the other's rows.
        assert hashes[("cues-noreason", cid)] != hashes[("cues-noreason+wording=directional", cid)]
        # The text-only mode is the same prompt in both runs.
        assert len({r["prompt_sha256"] for r in rows if r["mode"] == "transcript"}) == len(TEXTS)
    # At 0.05 the step is no change: both wordings write the paper's "No Change" line.
    for cid in TEXTS:
        assert (
            hashes[("cues-noreason{l=0.05,p=300}", cid)]
            == hashes[("cues-noreason{l=0.05,p=300}+wording=directional", cid)]
        )
    md = (out / "report" / "report.md").read_text()
    every = md[md.index("### Every mode") :]
    for name in (
        "cues-noreason",
        "cues-noreason+wording=directional",
        "cues-noreason+attack=rule+wording=directional",
    ):
        assert f"| `{name}` | 3 |" in every, name
    assert "`cues-noreason` vs `cues-noreason+wording=directional`" in md
    assert "Loudness 0.05, Pitch 300 Hz (directional wording)" in md


@pytest.mark.slow
def test_two_grids_one_per_wording_side_by_side(tmp_path):
    root = make_cue_root(tmp_path / "root")
    tiny = build_long_tiny(tmp_path / "tiny")
    out = tmp_path / "out"
    common = (
        "grid", str(root), "-m", "baseline:keyword", "-o", str(out), "--generator",
        f"hf:{tiny}", "--limit", "1", "--max-new-tokens", "4", "--cache-dir", str(tmp_path / "c"),
    )  # fmt: skip
    assert invoke(*common).exit_code == 0
    result = invoke(*common, "--cue-wording", "directional")
    assert result.exit_code == 0, result.output
    modes = {r["mode"] for r in rows_of(out)}
    assert {"cues", "cues+wording=directional", "cues+attack=rule+wording=directional"} <= modes
    md = (out / "report" / "report.md").read_text()
    by_method = md[md.index("### Winning rate by method") :].split("###")[1]
    assert "Ours (transcript, reasoning, vocal cues)" in by_method
    assert "Ours, directional loudness wording" in by_method
