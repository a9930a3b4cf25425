"""The ``hf`` export's dataset card says what the export holds, and its YAML is the Hub's.

The embedded sample is synthetic espeak-ng speech: its card must say so and
never describe DNIA's human speakers.  A root whose annotation is the pinned
release's gets the DNIA card; anything else a neutral one.  The YAML carries
the Hub's metadata fields and a ``dataset_info`` that ``datasets`` loads.
"""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import datasets
import numpy as np
import pyarrow.parquet as pq
import pytest
import soundfile
import yaml
from datasets.info import DatasetInfosDict
from huggingface_hub import DatasetCard, DatasetCardData

from dnia.errors import DniaError
from dnia.export import card as card_mod
from dnia.export import export
from dnia.export.built import load_built
from dnia.paths import sample_root
from dnia.root import open_root

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.DniaWarning")

#: Phrases of the real DNIA card that must never describe synthetic speech.
HUMAN_CLAIMS = (
    "Twenty volunteers",
    "consented",
    "Curated by:** Xingpeng Sun",
    "human listeners chose",
    "recorded directions",
)


def _raw(out: Path) -> str:
    return (out / "README.md").read_text(encoding="utf-8")


def _text(out: Path) -> str:
    """The card's text with every run of whitespace one space (the templates wrap lines)."""
    return " ".join(_raw(out).split())


def _meta(out: Path) -> dict:
    return yaml.safe_load(_raw(out).split("---\n")[1])


def _ground_truth() -> list[dict[str, str]]:
    with (sample_root() / "ground_truth.csv").open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def sample_export(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``dnia export dnia/sample --format hf`` (with a private cache)."""
    tmp = tmp_path_factory.mktemp("sample-export")
    mp = pytest.MonkeyPatch()
    mp.setenv("DNIA_CACHE_DIR", str(tmp / "cache"))
    mp.setenv("HF_DATASETS_CACHE", str(tmp / "hf"))
    try:
        export(sample_root(), "hf", tmp / "out")
    finally:
        mp.undo()
    return tmp / "out"


def test_the_sample_card_says_synthetic_espeak_ng_and_claims_no_humans(
    sample_export: Path,
) -> None:
    text = _raw(sample_export)
    body = " ".join(text.split("---\n", 2)[2].split())
    for claim in HUMAN_CLAIMS:
        assert claim not in text, claim
    assert body.lstrip().startswith("# DNIA sample: synthetic espeak-ng speech")
    assert "**This is not DNIA, and it holds no human speech.**" in body
    truth = _ground_truth()
    versions = sorted({r["espeak_ng"] for r in truth})
    assert f"espeak-ng {' and '.join(versions)}" in body
    for voice in {r["voice"] for r in truth}:
        assert f"`{voice}`" in body
    # Every cue put in, with the span the ground truth gives it.
    for r in truth:
        if r["cue"] != "none":
            span = f"{r['clip_id']} ({float(r['start_s']):.2f}-{float(r['end_s']):.2f} s)"
            assert span in body, span
    # What it lacks: no listening study, fewer clips than the release.
    assert "`votes` is null on all 10 rows" in body
    # Its label columns say what the labels are: the synthetic ground truth.
    label = next(ln for ln in text.splitlines() if ln.startswith("| `label` | class label"))
    assert label.endswith(
        "On this sample: the ground truth its synthetic speech was made to match "
        "(ground_truth.csv), not a person's choice. |"
    )
    assert "size: 10 clips, where the release has 500." in body
    assert "All 10 clips with audio are byte-identical to the synthetic clips" in body
    meta = _meta(sample_export)
    assert "synthetic" in meta["pretty_name"] and "synthetic" in meta["tags"]
    assert meta["license"] == "apache-2.0"
    assert "crowdsourced" not in meta["annotations_creators"] + meta["language_creators"]
    assert "machine-generated" in meta["language_creators"]


def test_the_sample_card_counts_are_the_data(sample_export: Path) -> None:
    text = _text(sample_export)
    records = open_root(sample_root()).records()
    n_lu = sum(1 for r in records if r.uncertainty == "LU")
    n_vu = len(records) - n_lu
    assert f"| this folder | {len(records)} | {n_lu} | {n_vu} | {len(records)} |" in text
    assert f"LU clips ({n_lu} here)" in text and f"VU clips ({n_vu} here)" in text
    clips = pq.read_table(sample_export / "data/clips/train-00000-of-00001.parquet")
    durations = clips.column("duration_s").to_pylist()
    assert (
        f"{len(durations)} of {len(records)} clips have audio, {sum(durations) / 60:.1f} min"
        in (text)
    )
    rates = sorted(set(clips.column("sample_rate").to_pylist()))
    assert "sample rate " + ", ".join(f"{r} Hz" for r in rates) in text


def test_the_card_yaml_validates_and_dataset_info_is_exact(sample_export: Path) -> None:
    card = DatasetCard.load(sample_export / "README.md")
    data = card.data
    assert isinstance(data, DatasetCardData)
    meta = data.to_dict()
    for key in (
        "pretty_name",
        "license",
        "language",
        "annotations_creators",
        "language_creators",
        "multilinguality",
        "size_categories",
        "source_datasets",
        "task_categories",
        "task_ids",
        "configs",
        "dataset_info",
    ):
        assert meta.get(key), key
    assert meta["language"] == ["en"] and meta["multilinguality"] == ["monolingual"]
    assert meta["size_categories"] == ["n<1K"]
    assert "multiple-choice-qa" in meta["task_ids"]
    # What the YAML says round-trips through the Hub's own class unchanged.
    assert DatasetCardData(**meta).to_dict() == meta

    infos = DatasetInfosDict.from_dataset_card_data(data)
    configs = {c["config_name"]: c for c in meta["configs"]}
    assert set(infos) == set(configs)
    for name, info in infos.items():
        files = sorted(sample_export.glob(configs[name]["data_files"][0]["path"]))
        schema = pq.read_schema(files[0])
        assert info.features == datasets.Features.from_arrow_schema(schema), name
        rows = sum(pq.read_metadata(f).num_rows for f in files)
        assert info.splits["train"].num_examples == rows, name
        assert info.download_size == sum(f.stat().st_size for f in files), name
        assert info.dataset_size == info.splits["train"].num_bytes > 0, name


def test_the_export_with_its_card_loads_with_datasets(sample_export: Path) -> None:
    meta = _meta(sample_export)
    infos = {i["config_name"]: i for i in meta["dataset_info"]}
    clips = datasets.load_dataset(str(sample_export), split="train")
    assert clips.num_rows == infos["clips"]["splits"][0]["num_examples"] == 10
    assert clips.features == datasets.Features._from_yaml_list(infos["clips"]["features"])
    assert clips.features["audio"] == datasets.Audio(decode=False)
    words = datasets.load_dataset(str(sample_export), "words", split="train")
    assert words.num_rows == infos["words"]["splits"][0]["num_examples"]
    assert words.features == datasets.Features._from_yaml_list(infos["words"]["features"])


def test_render_in_the_written_folder_gives_the_same_card(sample_export: Path) -> None:
    """``dataset_info`` measured in the written folder equals the one computed from the tables."""
    configs = _meta(sample_export)["configs"]
    data_files = {
        c["config_name"]: {f["split"]: f["path"] for f in c["data_files"]} for c in configs
    }
    built = load_built(sample_root(), list(data_files), embed_audio=True)
    measured = card_mod.render(built, data_files, load_path="out", folder=sample_export)
    assert measured == _raw(sample_export)


def test_a_root_with_the_release_annotation_gets_the_dnia_card(
    shared_dnia: Path, tmp_path: Path
) -> None:
    root = tmp_path / "full"
    root.mkdir()
    shutil.copyfile(shared_dnia / "annotation.csv", root / "annotation.csv")
    export(root, "hf", tmp_path / "out")
    text = _text(tmp_path / "out")
    assert "# DNIA: Disfluent Navigational Instruction Audio" in text
    assert "Twenty volunteers" in text and "synthetic" not in text
    assert "The human-chosen option as an index" in text and "On this sample" not in text
    assert "holds 500 of its 500 clips" in text
    meta = _meta(tmp_path / "out")
    assert meta["license"] == "apache-2.0"
    assert meta["pretty_name"] == "DNIA: Disfluent Navigational Instruction Audio"
    infos = {i["config_name"]: i for i in meta["dataset_info"]}
    assert infos["clips"]["splits"][0]["num_examples"] == 500


def test_release_rows_with_the_samples_audio_are_not_called_dnia(
    shared_dnia: Path, tmp_path: Path
) -> None:
    """The release's annotation over synthetic audio gets the neutral card, naming the clip."""
    root = tmp_path / "mixed"
    (root / "audio").mkdir(parents=True)
    with (shared_dnia / "annotation.csv").open(encoding="utf-8", newline="") as fh:
        lines = fh.read().splitlines(keepends=True)
    rows = list(csv.reader(lines))
    header, first = rows[0], rows[1]
    with (root / "annotation.csv").open("w", encoding="utf-8", newline="") as fh:
        csv.writer(fh).writerows([header, first])
    name = first[header.index("audio_name")]
    shutil.copyfile(sample_root() / "audio" / "LU_001.wav", root / "audio" / name)
    export(root, "hf", tmp_path / "out")
    text = _text(tmp_path / "out")
    assert "# A dataset in the DNIA layout" in text
    assert "1 of its 1 annotation rows match the pinned DNIA release's" in text
    assert f"the audio of 1 clip ({Path(name).stem}) is the sample's synthetic espeak-ng" in text
    for claim in HUMAN_CLAIMS:
        assert claim not in text, claim
    assert _meta(tmp_path / "out")["license"] == "unknown"


def test_the_early_release_is_described_neutrally(early_copy: Path, tmp_path: Path) -> None:
    """The early release's rows differ from the pinned release's: counts, no claims."""
    export(early_copy, "hf", tmp_path / "out")
    text = _text(tmp_path / "out")
    assert "# A dataset in the DNIA layout" in text
    assert "0 of its 6 annotation rows match the pinned DNIA release's and 0 the synthetic" in text
    assert "| this folder | 6 |" in text and "3 of 6 clips have audio" in text
    for claim in HUMAN_CLAIMS:
        assert claim not in text, claim
    meta = _meta(tmp_path / "out")
    assert meta["license"] == "unknown" and meta["annotations_creators"] == ["other"]
    assert datasets.load_dataset(str(tmp_path / "out"), split="train").num_rows == 6


def test_an_edited_sample_copy_keeps_saying_its_audio_is_synthetic(tmp_path: Path) -> None:
    root = tmp_path / "copy"
    shutil.copytree(sample_root(), root, ignore=shutil.ignore_patterns("derived"))
    # One clip's audio changed after synthesis (made quieter), one row's text edited.
    wav = root / "audio" / "VU_003.wav"
    samples, rate = soundfile.read(wav, dtype="int16")
    soundfile.write(wav, (samples // 2).astype(np.int16), rate, subtype="PCM_16")
    export(root, "hf", tmp_path / "as-sample")
    text = _text(tmp_path / "as-sample")
    assert "**This is not DNIA, and it holds no human speech.**" in text
    assert "9 of the 10 clips with audio are byte-identical to the synthetic clips" in text

    annotation = root / "annotation.csv"
    annotation.write_text(
        annotation.read_text(encoding="utf-8").replace("reception desk", "front desk", 1),
        encoding="utf-8",
    )
    export(root, "hf", tmp_path / "edited")
    text = _text(tmp_path / "edited")
    assert "# A dataset in the DNIA layout" in text
    assert "match the pinned DNIA release's and 9 the synthetic sample's" in text
    assert "the audio of 9 clips (" in text and "synthetic espeak-ng speech, not human" in text
    for claim in HUMAN_CLAIMS:
        assert claim not in text, claim


def test_a_broken_origin_template_is_one_line_naming_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "origin_x.md"
    bad.write_text("note\n<!-- section: title -->\nT\n<!-- section: intro -->\nI\n")
    with pytest.raises(DniaError, match=r"origin_x\.md: lacks the section\(s\) description"):
        card_mod.read_sections(bad)
    bad.write_text("<!-- section: title -->\nT\n<!-- section: title -->\nU\n")
    with pytest.raises(DniaError, match=r"origin_x\.md: section 'title' appears twice"):
        card_mod.read_sections(bad)


def test_the_card_lists_every_exported_column_with_its_schema_description(
    sample_export: Path,
) -> None:
    text = _raw(sample_export)
    for path in sorted(sample_export.glob("data/*/train-00000-of-*.parquet")):
        config = path.parent.name
        block = text.split(f"**{config}**\n\n| column | feature | description |", 1)[1]
        block = block.split("\n\n", 1)[0]
        for field in pq.read_schema(path):
            desc = (field.metadata or {}).get(b"description", b"").decode("utf-8")
            line = next(ln for ln in block.splitlines() if ln.startswith(f"| `{field.name}` |"))
            assert desc.replace("|", "\\|") in line, (config, field.name)
    assert "| `uncertainty` | class label: 0 = LU, 1 = VU |" in text
