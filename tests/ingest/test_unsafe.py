"""Crafted archives: every unsafe entry kind is refused, naming the entry, with nothing
written (no root, no temporary folder), and zip bombs are refused from their sizes."""

from __future__ import annotations

import os
import stat
import tarfile
import zipfile
from pathlib import Path

import pytest

from dnia.errors import EXIT_USAGE
from dnia.ingest import IngestError, ingest
from tests.ingest.archives import clips, make_tar, make_zip, tar_member
from tests.ingest.conftest import NAMES
from tests.synth import annotation_csv, row

ANN = annotation_csv([row("LU_001")])


def _refused(src: Path, tmp_path: Path, needle: str, **kwargs) -> str:
    before = sorted(p.name for p in tmp_path.iterdir())
    out = tmp_path / "out" / "root"
    with pytest.raises(IngestError) as err:
        ingest(src, out, **kwargs)
    msg = str(err.value)
    assert needle in msg, msg
    assert "\n" not in msg and err.value.exit_code == EXIT_USAGE
    assert not (tmp_path / "out").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    return msg


ZIP_NAMES = [
    ("/etc/evil.wav", "entry '/etc/evil.wav': absolute path"),
    ("C:/Windows/evil.wav", "entry 'C:/Windows/evil.wav': absolute path"),
    ("../evil.wav", "entry '../evil.wav': '..' in the path"),
    ("DNIA/audio/../../../evil.wav", "entry 'DNIA/audio/../../../evil.wav': '..' in the path"),
    ("DNIA\\..\\..\\evil.wav", "'..' in the path"),
]


@pytest.mark.parametrize(("name", "needle"), ZIP_NAMES)
def test_zip_paths_outside_the_root(tmp_path, name, needle):
    src = make_zip(tmp_path / "a.zip", {"annotation.csv": ANN, name: b"RIFF"})
    msg = _refused(src, tmp_path, needle)
    assert msg.endswith("refused, nothing was written")


ZIP_MODES = [
    (stat.S_IFLNK | 0o777, "is a symbolic link"),
    (stat.S_IFCHR | 0o644, "is a character device"),
    (stat.S_IFBLK | 0o644, "is a block device"),
    (stat.S_IFIFO | 0o644, "is a FIFO (named pipe)"),
    (stat.S_IFSOCK | 0o644, "is a socket"),
]


@pytest.mark.parametrize(("mode", "needle"), ZIP_MODES)
def test_zip_special_entries(tmp_path, mode, needle):
    files = {"annotation.csv": ANN, "audio/LU_001.wav": b"/etc/passwd"}
    src = make_zip(tmp_path / "a.zip", files, modes={"audio/LU_001.wav": mode})
    _refused(src, tmp_path, f"entry 'audio/LU_001.wav' {needle}")


def test_zip_encrypted_entry(tmp_path):
    src = make_zip(tmp_path / "a.zip", {"annotation.csv": ANN}, encrypted=["annotation.csv"])
    _refused(src, tmp_path, "entry 'annotation.csv' is encrypted")


def test_zip_duplicate_names(tmp_path):
    src = make_zip(tmp_path / "a.zip", [("annotation.csv", ANN), ("annotation.csv", b"other")])
    _refused(src, tmp_path, "entry 'annotation.csv' appears twice")


def test_zip_names_differing_only_in_case(tmp_path):
    files = {"annotation.csv": ANN, "audio/LU_001.wav": b"1", "Audio/lu_001.WAV": b"2"}
    src = make_zip(tmp_path / "a.zip", files)
    _refused(
        src,
        tmp_path,
        "entry 'Audio/lu_001.WAV' differs only in case from 'audio/LU_001.wav' (duplicate names)",
    )


def test_zip_entry_both_file_and_folder(tmp_path):
    src = make_zip(tmp_path / "a.zip", {"annotation.csv": ANN, "audio": b"x", "audio/a.wav": b"y"})
    _refused(src, tmp_path, "entry 'audio' is both a file and a folder ('audio/a.wav')")


TAR_SPECIALS = [
    (
        tar_member("audio/LU_001.wav", tarfile.SYMTYPE, "/etc/passwd"),
        "symbolic link (to '/etc/passwd')",
    ),
    (
        tar_member("audio/LU_002.wav", tarfile.LNKTYPE, "annotation.csv"),
        "hard link (to 'annotation.csv')",
    ),
    (tar_member("dev/tty", tarfile.CHRTYPE), "entry 'dev/tty' is a character device"),
    (tar_member("dev/sda", tarfile.BLKTYPE), "entry 'dev/sda' is a block device"),
    (
        tar_member("audio/pipe.wav", tarfile.FIFOTYPE),
        "entry 'audio/pipe.wav' is a FIFO (named pipe)",
    ),
]


@pytest.mark.parametrize(("member", "needle"), TAR_SPECIALS, ids=lambda v: getattr(v, "name", ""))
def test_tar_special_members(tmp_path, member, needle):
    src = make_tar(tmp_path / "a.tar.gz", {"annotation.csv": ANN}, special=[member])
    _refused(src, tmp_path, needle)


@pytest.mark.parametrize(
    ("name", "needle"),
    [("/abs/annotation.csv", "absolute path"), ("x/../../annotation.csv", "'..' in the path")],
)
def test_tar_paths_outside_the_root(tmp_path, name, needle):
    src = make_tar(tmp_path / "a.tar", {name: ANN}, mode="w")
    _refused(src, tmp_path, f"entry {name!r}: {needle}")


def test_tar_duplicates_exact_and_in_case(tmp_path):
    src = make_tar(tmp_path / "a.tgz", [("annotation.csv", ANN), ("annotation.csv", ANN)])
    _refused(src, tmp_path, "entry 'annotation.csv' appears twice")
    src = make_tar(tmp_path / "b.tgz", [("annotation.csv", ANN), ("ANNOTATION.CSV", ANN)])
    _refused(src, tmp_path, "entry 'ANNOTATION.CSV' differs only in case from 'annotation.csv'")


# --- zip bombs -------------------------------------------------------------------------------

ZEROS = bytes(24 * 1024 * 1024)  # 24 MiB of zeros deflate about 1000:1


def test_zip_entry_with_a_bomb_ratio(tmp_path):
    src = make_zip(tmp_path / "a.zip", {"annotation.csv": ANN, "audio/LU_001.wav": ZEROS})
    assert src.stat().st_size < 100_000
    msg = _refused(src, tmp_path, "entry 'audio/LU_001.wav' expands ")
    assert "more than the limit of 100:1 (--max-ratio); refused as a possible zip bomb" in msg


def test_compressed_tar_with_a_bomb_ratio(tmp_path):
    src = make_tar(tmp_path / "a.tar.gz", {"annotation.csv": ANN, "audio/LU_001.wav": ZEROS})
    msg = _refused(src, tmp_path, "more than the limit of 100:1 (--max-ratio)")
    assert f"({src.stat().st_size} to {len(ZEROS) + len(ANN)} bytes)" in msg
    # The same archive passes where the user allows the ratio.
    out = tmp_path / "ok"
    ingest(src, out, max_ratio=5000)
    assert (out / "audio" / "LU_001.wav").stat().st_size == len(ZEROS)


def test_archive_over_the_size_limit(tmp_path):
    src = make_zip(tmp_path / "a.zip", {"annotation.csv": ANN, **clips(NAMES)})
    total = sum(i.file_size for i in zipfile.ZipFile(src).infolist())
    msg = _refused(
        src,
        tmp_path,
        f"expands to {total} bytes, more than the limit of 20000 bytes",
        max_bytes=20_000,
    )
    assert "(--max-bytes)" in msg


def test_archive_with_too_many_entries(tmp_path):
    files = {"annotation.csv": ANN} | {f"junk/{i}.txt": b"" for i in range(12)}
    src = make_zip(tmp_path / "a.zip", files)
    _refused(src, tmp_path, "13 entries, more than the limit of 10", max_entries=10)


# --- folders ---------------------------------------------------------------------------------


def _folder(tmp_path: Path) -> Path:
    src = tmp_path / "src"
    (src / "audio").mkdir(parents=True)
    (src / "annotation.csv").write_bytes(ANN)
    return src


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs os.mkfifo")
def test_folder_with_a_fifo(tmp_path):
    src = _folder(tmp_path)
    os.mkfifo(src / "audio" / "LU_001.wav")
    _refused(src, tmp_path, "'audio/LU_001.wav' is a FIFO (named pipe)")


def test_folder_with_a_broken_link(tmp_path):
    src = _folder(tmp_path)
    (src / "audio" / "LU_001.wav").symlink_to(tmp_path / "gone.wav")
    _refused(src, tmp_path, "'audio/LU_001.wav' is a broken symbolic link")


def test_folder_names_differing_only_in_case(tmp_path):
    src = _folder(tmp_path)
    (src / "audio" / "LU_001.wav").write_bytes(b"1")
    (src / "audio" / "lu_001.wav").write_bytes(b"2")
    if len(list((src / "audio").iterdir())) < 2:
        pytest.skip("this file system ignores case")
    _refused(src, tmp_path, "differs only in case from")
