"""The report: the paper's table shapes, numbers against hand counts, CSV, JSON and PNGs."""

from __future__ import annotations

import csv
import json
import math

import pytest

from dnia.errors import DniaError
from dnia.eval.append_log import identity_key
from dnia.eval.metrics import kl_divergence, rho
from dnia.eval.report import (
    METHOD_LABELS,
    SIGN_SLIP_NOTE,
    ablation_rows,
    attack_rows,
    by_llm_rows,
    by_method_rows,
    sensitivity_rows,
    write_report,
)
from dnia.eval.results import ResultsFile, item_sha256
from dnia.eval.run.current import RunInfo, record_mode
from dnia.labels import smoothed_one_hot

CLIPS = [("LU_001", "LU", 1), ("LU_002", "LU", 2), ("VU_001", "VU", 1), ("VU_002", "VU", 4)]

#: mode -> picks for the four clips (labels 1, 2, 1, 4)
PICKS_M1 = {
    "transcript": [0, 0, 0, 0],  # 0 %
    "reasoning": [1, 2, 0, 0],  # 50 %: LU 100 %, VU 0 %
    "cues": [1, 2, 1, 4],  # 100 %
    "cues+attack=rule": [1, 0, 1, 0],  # 50 %: decrease 50 %
    "transcript+attack=rule": [0, 0, 0, 0],
    "cues-noreason[pitch]": [1, 0, 0, 0],  # 25 %
    "cues{l=0.05,p=500}": [1, 2, 1, 0],  # 75 %
}


def logprobs_for(pick: int) -> list[float]:
    return [-0.1 if i == pick else -3.0 - i for i in range(5)]


def write_rows(out, identity, picks_by_mode, spec):
    key = identity_key(identity)
    path = out / "results" / f"{identity['model']}.jsonl"
    rows = []
    for mode, picks in picks_by_mode.items():
        for (cid, u, label), p in zip(CLIPS, picks):
            lp = logprobs_for(p)
            dist = [float(x) for x in rho(lp)]
            star = smoothed_one_hot(label)
            rows.append(
                {
                    "clip_id": cid,
                    "mode": mode,
                    "prompt_sha256": f"{mode}-{cid}",
                    "logprobs": lp,
                    "rho": dist,
                    "pick": p,
                    "label": label,
                    "uncertainty": u,
                    "label_distribution": star,
                    "label_source": "majority, smoothed eps=0.05",
                    "kl": kl_divergence(dist, star),
                    "scorer": identity,
                    "scorer_key": key,
                    "spec": spec,
                }
            )
    with ResultsFile(path) as f:
        f.append(rows)
    record(out, rows)
    return rows


def record(out, rows):
    """Record ``rows`` as a run's items, as the runner does after each mode."""
    run = RunInfo.new({cid: f"fingerprint-{cid}" for cid, _, _ in CLIPS})
    modes: dict[str, dict[str, str]] = {}
    for r in rows:
        modes.setdefault(r["mode"], {})[r["clip_id"]] = item_sha256(r)
    for mode, items in modes.items():
        key, spec = rows[0]["scorer_key"], rows[0]["spec"]
        record_mode(out, run, scorer_key=key, spec=spec, mode=mode, items=items)


@pytest.fixture
def results_dir(tmp_path):
    out = tmp_path / "out"
    rows = write_rows(out, {"backend": "baseline", "model": "m1"}, PICKS_M1, "baseline:m1")
    write_rows(
        out, {"backend": "baseline", "model": "m2"}, {"transcript": [1, 1, 1, 1]}, "baseline:m2"
    )
    return out, rows


def test_tables_in_the_papers_shapes(results_dir):
    out, _ = results_dir
    data = write_report(out, resamples=300).data
    assert data.models == ["baseline:m1", "baseline:m2"]
    methods = by_method_rows(data, "baseline:m1")
    assert [r[0] for r in methods] == list(METHOD_LABELS.values())
    # columns All, VU, LU
    assert [c.winning_rate for c in methods[1][2:]] == [0.5, 0.0, 1.0]
    abl = ablation_rows(data, "baseline:m1")
    assert len(abl) == 8
    assert abl[0][:5] == ["no", "no", "no", "transcript", "reasoning"]
    assert abl[1][:5] == ["yes", "no", "no", "cues-noreason[pitch]", "cues[pitch]"]
    assert abl[1][5].winning_rate == 0.25 and abl[1][8] is None  # cues[pitch] not run
    assert abl[7][8].winning_rate == 1.0  # cues, All
    attacks = attack_rows(data, "baseline:m1")
    assert [e["mode"] for e in attacks] == ["cues", "transcript"]
    cues_attack = next(e for e in attacks if e["mode"] == "cues")
    assert cues_attack["groups"]["All"][2] == pytest.approx(0.5)
    assert math.isnan(next(e for e in attacks if e["mode"] == "transcript")["groups"]["All"][2])
    sens = sensitivity_rows(data, "baseline:m1")
    assert [r[:3] for r in sens] == [[0.05, 500.0, "cues{l=0.05,p=500}"]]
    assert sens[0][3].winning_rate == 0.75
    assert data.human["All"] == {"A": 0, "B": 2, "C": 1, "D": 0, "E": 1}


def test_markdown_csv_and_json(results_dir):
    out, rows = results_dir
    written = write_report(out, resamples=300)
    md = (written.folder / "report.md").read_text()
    for heading in (
        "### Winning rate by method",
        "### Ablation: winning rate by vocal cue",
        "### Under the adversarial attack",
        "### Threshold sensitivity",
        "### Confidence C(rho)",
        "### Choice distribution",
        "### Paired tests (McNemar, same clips)",
        "## baseline:m2",
    ):
        assert heading in md
    assert SIGN_SLIP_NOTE in md
    assert "| Decrease (in percentage) | 50.00% | 50.00% | 50.00% |" in md
    assert "| Loudness 0.05, Pitch 500 Hz | 0.750 | 1.000 | 0.500 |" in md
    with open(written.folder / "winning_rates.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == len(PICKS_M1) * 3 + 3
    # every winning rate and mean confidence recomputed from the rows by hand
    for rec in table:
        members = [
            r
            for r in rows
            if rec["model"] == "baseline:m1"
            and r["mode"] == rec["mode"]
            and (rec["group"] == "All" or r["uncertainty"] == rec["group"])
        ]
        if rec["model"] != "baseline:m1":
            continue
        wr = sum(r["pick"] == r["label"] for r in members) / len(members)
        assert float(rec["winning_rate"]) == pytest.approx(wr)
        conf = [1 / r["kl"] for r in members]
        assert float(rec["confidence_mean"]) == pytest.approx(sum(conf) / len(conf))
        assert float(rec["ci_low"]) <= wr <= float(rec["ci_high"])
    with open(written.folder / "mcnemar.csv", newline="") as fh:
        tests = {
            (t["mode_a"], t["mode_b"]): t for t in csv.DictReader(fh) if t["model"] == "baseline:m1"
        }
    t = tests[("transcript", "cues")]
    assert (t["only_a_right"], t["only_b_right"], t["method"]) == ("0", "4", "exact")
    assert float(t["p_value"]) == pytest.approx(2 * 0.5**4)
    assert ("cues", "cues+attack=rule") in tests
    summary = json.loads((written.folder / "summary.json").read_text())
    assert summary["models"] == ["baseline:m1", "baseline:m2"]
    with open(written.folder / "attack.csv", newline="") as fh:
        att = [r for r in csv.DictReader(fh) if r["mode"] == "cues" and r["group"] == "All"]
    assert float(att[0]["decrease_ratio"]) == pytest.approx(0.5)


def test_plots_are_pngs(results_dir):
    import matplotlib.image as mpimg  # deferred: matplotlib, for this test only

    out, _ = results_dir
    written = write_report(out, resamples=300)
    for name in ("choice_distribution.png", "confidence.png", "winning_rate.png"):
        path = written.folder / name
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        image = mpimg.imread(path)
        assert image.shape[0] > 300 and image.shape[1] > 600
        # two models: two panels stacked, so taller than wide / 2
        assert image.shape[0] > image.shape[1] / 2


def test_the_recorded_row_of_a_clip_wins_not_the_last_appended(tmp_path):
    out = tmp_path / "out"
    identity = {"backend": "baseline", "model": "m1"}
    first = write_rows(out, identity, {"transcript": [0, 0, 0, 0]}, "baseline:m1")
    # a re-run with another prompt (say, other reasonings) appends new rows for the same clips
    path = out / "results" / "m1.jsonl"
    again = [dict(r, prompt_sha256=r["prompt_sha256"] + "-v2", pick=r["label"]) for r in first]
    with ResultsFile(path) as f:
        f.append(again)
    assert len(path.read_text().splitlines()) == 8
    record(out, again)
    data = write_report(out, resamples=200, plots=False).data
    assert data.cell("baseline:m1", "transcript", "All").winning_rate == 1.0
    assert data.cell("baseline:m1", "transcript", "All").n == 4
    assert data.ignored == 4
    # the record, not the file order, says which row is current: back to the first prompts
    record(out, first)
    data = write_report(out, resamples=200, plots=False).data
    assert data.cell("baseline:m1", "transcript", "All").winning_rate == 0.0
    assert data.ignored == 4


def test_no_results_is_a_clear_error(tmp_path):
    with pytest.raises(DniaError, match="no such folder"):
        write_report(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DniaError, match="no results; run 'dnia eval ROOT --model SPEC"):
        write_report(tmp_path / "empty")


def test_by_llm_table_when_several_models(results_dir):
    out, _ = results_dir
    written = write_report(out, resamples=300, plots=False)
    md = (written.folder / "report.md").read_text()
    assert "## Winning rate on different LLMs" in md
    assert "| baseline:m1 (Transcription Only) | 0.00%" in md
    assert "| baseline:m1 (Beyond Text) | 100.00%" in md
    assert "| baseline:m2 (Transcription Only) | 50.00%" in md
    with open(written.folder / "by_llm.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["row"] for r in rows if r["group"] == "All"] == [
        "baseline:m1 (Transcription Only)",
        "baseline:m1 (Beyond Text)",
        "baseline:m2 (Transcription Only)",
    ]
    with open(written.folder / "by_method.csv", newline="") as fh:
        methods = [
            r for r in csv.DictReader(fh) if r["model"] == "baseline:m1" and r["group"] == "LU"
        ]
    assert [(r["mode"], float(r["winning_rate"])) for r in methods] == [
        ("transcript", 0.0),
        ("reasoning", 1.0),
        ("cues", 1.0),
    ]


def test_model_labels_are_short_and_unique(tmp_path):
    out = tmp_path / "out"
    write_rows(
        out, {"backend": "hf", "model": "a"}, {"transcript": [0] * 4}, "hf:/models/x/SmolLM2"
    )
    write_rows(out, {"backend": "hf", "model": "b"}, {"transcript": [1] * 4}, "hf:/other/SmolLM2/")
    models = write_report(out, resamples=100, plots=False).data.models
    assert len(models) == 2 and all(m.startswith("hf:SmolLM2 [") for m in models)


def _hand_confidence(pick: int, label: int) -> float:
    return 1 / kl_divergence([float(x) for x in rho(logprobs_for(pick))], smoothed_one_hot(label))


def test_confidence_where_the_model_agrees_figure_3a(results_dir):
    out, _ = results_dir
    written = write_report(out, resamples=300)
    labels = [label for _, _, label in CLIPS]
    with open(written.folder / "confidence_agree.csv", newline="") as fh:
        table = {(r["model"], r["mode"], r["group"]): r for r in csv.DictReader(fh)}
    # reasoning picks [1, 2, 0, 0] against labels [1, 2, 1, 4]: the two LU clips agree
    rec = table[("baseline:m1", "reasoning", "All")]
    assert (rec["n"], rec["n_agree"], rec["n_infinite"]) == ("4", "2", "0")
    hand = [_hand_confidence(p, lab) for p, lab in zip([1, 2], labels[:2])]
    assert float(rec["confidence_mean"]) == pytest.approx(sum(hand) / 2)
    assert float(rec["confidence_std"]) == pytest.approx(abs(hand[0] - hand[1]) / math.sqrt(2))
    assert float(rec["ci_low"]) <= float(rec["confidence_mean"]) <= float(rec["ci_high"])
    assert table[("baseline:m1", "reasoning", "LU")]["confidence_mean"] == rec["confidence_mean"]
    vu = table[("baseline:m1", "reasoning", "VU")]
    assert (vu["n_agree"], vu["confidence_mean"], vu["ci_low"]) == ("0", "", "")
    md = (written.folder / "report.md").read_text()
    assert "### Confidence where the model agrees with the humans (the paper's Figure 3a)" in md
    assert "- (0 of 2)" in md
    summary = json.loads((written.folder / "summary.json").read_text())
    entry = next(
        e
        for e in summary["confidence_agree"]
        if (e["model"], e["mode"], e["group"]) == ("baseline:m1", "reasoning", "All")
    )
    assert entry["n_agree"] == 2
    assert entry["mean"]["estimate"] == pytest.approx(sum(hand) / 2)
    assert (written.folder / "confidence_agree.png").read_bytes()[:4] == b"\x89PNG"


def test_confidence_change_between_text_and_vocal_modes(results_dir):
    out, _ = results_dir
    written = write_report(out, resamples=300)
    labels = [label for _, _, label in CLIPS]
    with open(written.folder / "confidence_change.csv", newline="") as fh:
        table = [r for r in csv.DictReader(fh) if r["model"] == "baseline:m1"]
    pairs = list(dict.fromkeys((r["text_mode"], r["vocal_mode"]) for r in table))
    assert pairs == [
        ("transcript", "cues"),
        ("reasoning", "cues"),
        ("transcript", "cues-noreason[pitch]"),
        ("reasoning", "cues{l=0.05,p=500}"),
    ]  # cues+attack=rule has no reasoning+attack=rule to compare with
    for text, vocal in pairs:
        for group, idx in (("All", [0, 1, 2, 3]), ("LU", [0, 1]), ("VU", [2, 3])):
            diffs = [
                _hand_confidence(PICKS_M1[vocal][i], labels[i])
                - _hand_confidence(PICKS_M1[text][i], labels[i])
                for i in idx
            ]
            (rec,) = [
                r
                for r in table
                if (r["text_mode"], r["vocal_mode"], r["group"]) == (text, vocal, group)
            ]
            assert int(rec["n"]) == len(idx) and rec["n_infinite"] == "0"
            assert float(rec["change"]) == pytest.approx(sum(diffs) / len(diffs))
            assert float(rec["confidence_vocal"]) - float(rec["confidence_text"]) == (
                pytest.approx(float(rec["change"]))
            )
            assert int(rec["n_increase"]) == sum(d > 0 for d in diffs)
            assert float(rec["ci_low"]) <= float(rec["change"]) <= float(rec["ci_high"])
    md = (written.folder / "report.md").read_text()
    assert "### Confidence change dC = C(vocal) - C(text), same clips" in md
    assert "| `transcript` -> `cues` |" in md
    summary = json.loads((written.folder / "summary.json").read_text())
    first = summary["confidence_change"][0]
    assert (first["text_mode"], first["vocal_mode"], first["group"]) == (
        "transcript",
        "cues",
        "All",
    )
    assert first["change"]["estimate"] == pytest.approx(float(table[0]["change"]))


def test_audio_rows_sit_beside_the_text_rows(tmp_path):
    out = tmp_path / "out"
    write_rows(out, {"backend": "baseline", "model": "m1"}, PICKS_M1, "baseline:m1")
    heard = {
        "transcript": [0, 0, 0, 0],  # 0 %
        "audio": [1, 2, 0, 0],  # 50 %
        "audio+transcript": [1, 2, 1, 0],  # 75 %
        "cues": [1, 0, 0, 0],  # 25 %
        "audio+cues": [1, 2, 1, 4],  # 100 %
    }
    write_rows(out, {"backend": "hf-audio", "model": "tiny-audio"}, heard, "hf-audio:tiny-audio")
    written = write_report(out, resamples=300, plots=False)
    data = written.data
    llm = [r[0] for r in by_llm_rows(data)]
    assert llm == [
        "baseline:m1 (Transcription Only)",
        "baseline:m1 (Beyond Text)",
        "hf-audio:tiny-audio (Transcription Only)",
        "hf-audio:tiny-audio (Beyond Text)",
        "hf-audio:tiny-audio (Audio Only)",
        "hf-audio:tiny-audio (Audio + Transcription)",
        "hf-audio:tiny-audio (Audio + Beyond Text)",
    ]
    methods = by_method_rows(data, "hf-audio:tiny-audio")
    assert [(r[1], r[2].winning_rate) for r in methods] == [
        ("transcript", 0.0),
        ("cues", 0.25),
        ("audio", 0.5),
        ("audio+transcript", 0.75),
        ("audio+cues", 1.0),
    ]
    assert all(r[2].ci_low <= r[2].winning_rate <= r[2].ci_high for r in methods)
    pairs = {
        (t["mode_a"], t["mode_b"]) for t in data.mcnemar if t["model"] == "hf-audio:tiny-audio"
    }
    assert {
        ("transcript", "audio"),
        ("audio", "audio+transcript"),
        ("cues", "audio"),
        ("cues", "audio+transcript"),
        ("audio+transcript", "audio+cues"),
        ("cues", "audio+cues"),
        ("transcript", "audio+transcript"),
    } <= pairs
    md = (written.folder / "report.md").read_text()
    assert "| hf-audio:tiny-audio (Audio + Beyond Text) | 100.00%" in md
    assert "| Audio only (the clip in place of the transcript) | 50.00%" in md


def test_a_fourth_cue_kind_gets_its_own_column_in_every_ablation_table(tmp_path, monkeypatch):
    """A kind registered by one row of ``dnia.cue_kinds.KINDS`` is a column of the ablation
    rows, CSV and markdown, after the paper's three: nothing shifts."""
    from dnia import cue_kinds as kinds

    monkeypatch.setattr(
        kinds, "KINDS", (*kinds.KINDS, kinds.CueKind("tempo", "Speaking rate", position=3))
    )
    out = tmp_path / "out"
    picks = {**PICKS_M1, "cues-noreason[tempo]": [1, 2, 0, 0], "cues[pitch,tempo]": [1, 2, 1, 0]}
    write_rows(out, {"backend": "baseline", "model": "m1"}, picks, "baseline:m1")
    data = write_report(out, plots=False, resamples=100).data
    abl = ablation_rows(data, "baseline:m1")
    assert len(abl) == 16  # every subset of four kinds
    tempo = next(r for r in abl if r[4] == "cues-noreason[tempo]")
    assert tempo[:6] == ["no", "no", "no", "yes", "cues-noreason[tempo]", "cues[tempo]"]
    assert tempo[6].winning_rate == 0.5  # All, without reasoning
    both = next(r for r in abl if r[5] == "cues[pitch,tempo]")
    assert both[:4] == ["yes", "no", "no", "yes"] and both[9].winning_rate == 0.75
    with open(out / "report" / "ablation.csv", encoding="utf-8", newline="") as f:
        table = list(csv.DictReader(f))
    assert list(table[0])[:6] == ["model", "pitch", "loudness", "duration", "tempo", "reasoning"]
    row = next(r for r in table if r["mode"] == "cues-noreason[tempo]" and r["group"] == "All")
    assert (row["tempo"], row["pitch"], row["winning_rate"]) == ("yes", "no", "0.5")
    md = (out / "report" / "report.md").read_text(encoding="utf-8")
    assert "| Pitch | Loudness | Duration | Tempo | Without reasoning All |" in md
