"""ingest(): a root from whatever layout a zip, a tar or a folder has."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import pytest

from dnia.ingest import IngestError, finish_root, ingest
from dnia.ingest.stage import copy_exact
from tests.ingest.archives import clips, make_tar, make_zip, wav_bytes
from tests.ingest.conftest import NAMES


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def _no_leftovers(tmp_path: Path) -> None:
    assert not [p for p in tmp_path.rglob(".dnia-ingest-*")]


def _laid_out(root) -> dict:
    """The root's files, less the marker of the ingest that laid it out (checked here)."""
    tree = _tree(root)
    assert json.loads(tree.pop(".dnia-output.json"))["command"] == "ingest"
    return tree


def test_github_style_zip_with_nested_audio(tmp_path, out, annotation_bytes):
    files = {
        "DNIA-dataset-main/README.md": b"# DNIA\n",
        "DNIA-dataset-main/DNIA/annotation.csv": annotation_bytes,
        **clips(NAMES, "DNIA-dataset-main/DNIA/audio/", seconds=12.0, sr=48000),
    }
    src = make_zip(tmp_path / "repo.zip", files)
    res = ingest(src, out)
    assert (res.kind, res.audio_files, res.left_out, res.replaced) == ("zip", 3, 1, False)
    assert res.annotation_from == "repo.zip:DNIA-dataset-main/DNIA/annotation.csv"
    expected = {"annotation.csv": annotation_bytes}
    expected |= {f"audio/{n}": files[f"DNIA-dataset-main/DNIA/audio/{n}"] for n in NAMES}
    assert _laid_out(out) == expected
    report, written = finish_root(out, jobs=1)
    assert written == 3 and (out / "data_manifest.csv").is_file()
    assert report.ok and not report.findings, report.render()
    _no_leftovers(tmp_path)


@pytest.mark.parametrize("mode", ["w:gz", "w:bz2", "w:xz", "w"])
def test_tar_with_audio_beside_the_csv(tmp_path, out, annotation_bytes, mode):
    files = {"annotation.csv": annotation_bytes, **clips(NAMES)}
    src = make_tar(tmp_path / "dnia.tar", files, mode=mode)
    res = ingest(src, out)
    assert res.kind == "tar" and res.audio_files == 3
    assert _laid_out(out) == {"annotation.csv": annotation_bytes} | {
        f"audio/{n}": files[n] for n in NAMES
    }


def test_clips_spread_over_folders_are_laid_out_flat(tmp_path, out, annotation_bytes):
    files = {
        "release/meta/annotation.csv": annotation_bytes,
        "release/LU/LU_001.wav": wav_bytes(seed=1),
        "release/LU/LU_002.wav": wav_bytes(seed=2),
        "release/VU/deep/VU_003.wav": wav_bytes(seed=3),
    }
    res = ingest(make_tar(tmp_path / "a.tgz", files), out)
    assert sorted(p.name for p in (out / "audio").iterdir()) == NAMES
    assert (out / "audio" / "VU_003.wav").read_bytes() == files["release/VU/deep/VU_003.wav"]
    assert res.left_out == 0


def test_macos_junk_and_hidden_files_are_left_out(tmp_path, out, annotation_bytes):
    files = {
        "DNIA/annotation.csv": annotation_bytes,
        "__MACOSX/DNIA/._annotation.csv": b"\x00\x05\x16\x07",
        "__MACOSX/DNIA/audio/._LU_001.wav": b"\x00\x05\x16\x07",
        "DNIA/.DS_Store": b"\x00\x00\x00\x01Bud1",
        "DNIA/audio/._LU_001.wav": b"\x00\x05\x16\x07",
        **clips(NAMES, "DNIA/audio/"),
    }
    res = ingest(make_zip(tmp_path / "a.zip", files), out)
    assert res.audio_files == 3 and res.left_out == 4
    assert sorted(p.name for p in (out / "audio").iterdir()) == NAMES


def test_the_real_early_release_folder(early_release, out):
    res = ingest(early_release, out)
    assert res.kind == "folder"
    assert (out / "annotation.csv").read_bytes() == (early_release / "annotation.csv").read_bytes()
    src_audio = sorted((early_release / "audio").glob("*.wav"))
    assert len(src_audio) == 3 and res.audio_files == 3
    for p in src_audio:
        assert (out / "audio" / p.name).read_bytes() == p.read_bytes()
    report, written = finish_root(out, jobs=1)
    assert written == 6  # six rows, three of them without audio (see ../shared/dnia/README.md)
    missing = [f.clip_id for f in report.errors if f.check == "audio.missing"]
    assert len(missing) == 3 and report.summary["layout"] == "early"


def test_folder_symlinks_inside_are_followed_only_when_asked(tmp_path, out, annotation_bytes):
    src = tmp_path / "src"
    store = src / "store"
    store.mkdir(parents=True)
    for name, data in clips(NAMES).items():
        (store / name).write_bytes(data)
    (src / "annotation.csv").write_bytes(annotation_bytes)
    (src / "audio").symlink_to(store, target_is_directory=True)
    (src / "loop").symlink_to(src, target_is_directory=True)  # a cycle must not hang
    with pytest.raises(IngestError, match=r"'audio' is a symbolic link \(to "):
        ingest(src, out)
    assert not out.parent.exists()
    ingest(src, out, follow_links=True)
    for n in NAMES:
        p = out / "audio" / n
        assert not p.is_symlink() and p.read_bytes() == (store / n).read_bytes()


def test_folder_symlinks_out_of_the_source_are_refused(tmp_path, out, annotation_bytes):
    store = tmp_path / "store"
    store.mkdir()
    for name, data in clips(NAMES).items():
        (store / name).write_bytes(data)
    src = tmp_path / "src"
    src.mkdir()
    (src / "annotation.csv").write_bytes(annotation_bytes)
    (src / "audio").symlink_to(store, target_is_directory=True)
    for follow in (False, True):
        with pytest.raises(IngestError) as err:
            ingest(src, out, follow_links=follow)
        assert str(err.value) == (
            f"{src}: 'audio' is a symbolic link to {str(store)!r}, outside {src} (a link out "
            "of SOURCE is never copied, even with --follow-links); refused, nothing was written"
        )
        assert not out.parent.exists()


def test_annotation_given_separately(tmp_path, out, annotation_bytes):
    # The release's audio archive holds only audio; the annotation comes from GitHub.
    src = make_zip(tmp_path / "audio.zip", clips(NAMES, "audio/"))
    with pytest.raises(IngestError) as err:
        ingest(src, out)
    assert str(err.value) == (
        f"{src}: no annotation.csv inside; pass --annotation FILE (the release's audio archive "
        "holds only audio: 'dnia download' fetches the annotation from GitHub)"
    )
    assert not out.parent.exists()
    ann = tmp_path / "annotation.csv"
    ann.write_bytes(annotation_bytes)
    res = ingest(src, out, annotation=ann)
    assert (
        res.annotation_from == str(ann)
        and (out / "annotation.csv").read_bytes() == annotation_bytes
    )


def test_given_annotation_wins_over_the_archives(tmp_path, out, annotation_bytes):
    src = make_zip(tmp_path / "a.zip", {"x/annotation.csv": b"old", **clips(NAMES, "x/")})
    ann = tmp_path / "mine.csv"
    ann.write_bytes(annotation_bytes)
    res = ingest(src, out, annotation=ann)
    assert (out / "annotation.csv").read_bytes() == annotation_bytes
    assert res.notes == [f"used --annotation {ann}; x/annotation.csv was left out"]


def test_two_annotations_are_ambiguous(tmp_path, out, annotation_bytes):
    src = make_zip(
        tmp_path / "a.zip", {"a/annotation.csv": annotation_bytes, "b/Annotation.csv": b"x"}
    )
    with pytest.raises(IngestError, match=r"2 files named annotation.csv \(a/annotation.csv, "):
        ingest(src, out)
    assert not out.parent.exists()


def test_two_clips_of_one_name_are_ambiguous(tmp_path, out, annotation_bytes):
    files = {"annotation.csv": annotation_bytes, "raw/LU_001.wav": b"1", "norm/LU_001.wav": b"2"}
    with pytest.raises(IngestError) as err:
        ingest(make_zip(tmp_path / "a.zip", files), out)
    assert "two audio files named LU_001.wav: raw/LU_001.wav and norm/LU_001.wav" in str(err.value)
    assert not out.parent.exists()


def test_existing_root_needs_force_and_keeps_derived(tmp_path, out, annotation_bytes):
    first = make_zip(tmp_path / "1.zip", {"annotation.csv": annotation_bytes, **clips(NAMES)})
    ingest(first, out)
    finish_root(out, jobs=1)
    (out / "derived").mkdir()
    (out / "derived" / "words.parquet").write_bytes(b"PAR1")
    before = _tree(out)
    second = make_zip(
        tmp_path / "2.zip", {"annotation.csv": annotation_bytes, **clips(NAMES[:2], seconds=0.7)}
    )
    with pytest.raises(IngestError, match=r"already holds annotation.csv and audio; pass --force"):
        ingest(second, out)
    assert _tree(out) == before
    res = ingest(second, out, force=True)
    assert res.replaced
    assert sorted(p.name for p in (out / "audio").iterdir()) == NAMES[:2]
    assert not (out / "data_manifest.csv").exists()  # it described the old copy
    assert (out / "derived" / "words.parquet").read_bytes() == b"PAR1"
    assert sorted(p.name for p in out.iterdir()) == [
        ".dnia-output.json",
        "annotation.csv",
        "audio",
        "derived",
    ]


def test_failed_replacement_leaves_the_old_root(tmp_path, out, annotation_bytes):
    ingest(make_zip(tmp_path / "1.zip", {"annotation.csv": annotation_bytes, **clips(NAMES)}), out)
    before = _tree(out)
    bad = make_zip(tmp_path / "2.zip", {"annotation.csv": annotation_bytes, "../x.wav": b""})
    with pytest.raises(IngestError):
        ingest(bad, out, force=True)
    assert _tree(out) == before
    _no_leftovers(tmp_path)


def test_corrupt_entry_stops_with_nothing_written(tmp_path, out, annotation_bytes):
    src = make_zip(
        tmp_path / "a.zip",
        {"annotation.csv": annotation_bytes, **clips(NAMES)},
        compression=zipfile.ZIP_STORED,
    )
    data = bytearray(src.read_bytes())
    at = data.index(b"VU_003.wavRIFF") + 400  # inside VU_003's samples (stored, not deflated)
    data[at] ^= 0xFF
    src.write_bytes(bytes(data))
    with pytest.raises(IngestError, match=r"entry 'VU_003.wav': corrupt \(BadZipFile: Bad CRC-32"):
        ingest(src, out)
    assert not out.exists()
    _no_leftovers(tmp_path)


def test_not_an_archive(tmp_path, out):
    src = tmp_path / "audio.zip"
    src.write_bytes(b"<!DOCTYPE html><html>quota exceeded</html>")
    with pytest.raises(IngestError, match=r"audio.zip: not a readable zip or tar archive"):
        ingest(src, out)
    with pytest.raises(IngestError, match=r"nope: no such file or folder"):
        ingest(tmp_path / "nope", out)


def test_root_inside_the_source_folder_is_refused(tmp_path, annotation_bytes):
    src = tmp_path / "src"
    src.mkdir()
    (src / "annotation.csv").write_bytes(annotation_bytes)
    for target in (src, src / "root", tmp_path):
        with pytest.raises(IngestError, match=r"the same folder or one holds the other"):
            ingest(src, target)


def test_bytes_are_counted_while_copying(tmp_path):
    # Whatever a reader yields beyond the size the entry declared stops the copy.
    with pytest.raises(IngestError, match=r"x.wav: yields more than the 10 bytes it declares"):
        copy_exact(io.BytesIO(b"0123456789A"), tmp_path / "x", 10, "x.wav")
    with pytest.raises(IngestError, match=r"x.wav: 9 bytes where 10 were declared"):
        copy_exact(io.BytesIO(b"012345678"), tmp_path / "x", 10, "x.wav")
    assert copy_exact(io.BytesIO(b"0123456789"), tmp_path / "x", 10, "x.wav") == 10
