"""Symbolic links and file modes in ``dnia ingest``, run as a user runs it: real folders
built from the embedded sample, real links, ``python -m dnia.cli`` in a subprocess with
its own umask.

A folder's links are refused by default (exit 2, one line naming the link, nothing
written); ``--follow-links`` copies the bytes of a link whose target lies inside the
source; a link out of the source (a stand-in for ``/etc/shadow``), a broken link and a
loop are refused always.  Copies are never more readable than their source, and the
root and ``audio/`` get ``0o777 & ~umask``.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

import dnia.ingest.lay_out as mod
from dnia.errors import EXIT_USAGE
from dnia.ingest import IngestError, ingest
from tests.download.server import ANNOTATION_ROUTE, Served, drive_form_flow, serve, start
from tests.ingest.archives import clips, make_tar, make_zip, tar_member

pytestmark = pytest.mark.skipif(
    not hasattr(os, "symlink") or sys.platform == "win32", reason="needs POSIX links and modes"
)

SAMPLE = Path(__file__).resolve().parents[2] / "dnia" / "sample"
CLIPS = ["LU_001.wav", "LU_002.wav", "VU_001.wav"]
SECRET = b"root:$6$not-really-a-hash$SECRET-BYTES-4f1c9a:19000:0:99999:7:::\n" * 8


def dnia(*args: str, umask: int = 0o022) -> subprocess.CompletedProcess[str]:
    """``python -m dnia.cli ARGS`` in a subprocess whose umask is ``umask``."""
    return subprocess.run(
        [sys.executable, "-m", "dnia.cli", *args],
        capture_output=True,
        text=True,
        preexec_fn=lambda: os.umask(umask),
        timeout=300,
        check=False,
    )


def make_source(tmp_path: Path) -> Path:
    """``tmp/SRC``: the sample's annotation and three of its clips, all 0644."""
    src = tmp_path / "SRC"
    (src / "audio").mkdir(parents=True)
    shutil.copyfile(SAMPLE / "annotation.csv", src / "annotation.csv")
    (src / "annotation.csv").chmod(0o644)
    for name in CLIPS:
        shutil.copyfile(SAMPLE / "audio" / name, src / "audio" / name)
        (src / "audio" / name).chmod(0o644)
    return src


def make_secret(tmp_path: Path) -> Path:
    """A private file outside any source, standing in for ``/etc/shadow``."""
    (tmp_path / "etc").mkdir()
    secret = tmp_path / "etc" / "shadow"
    secret.write_bytes(SECRET)
    secret.chmod(0o600)
    return secret


def root_of(tmp_path: Path) -> Path:
    return tmp_path / "out" / "ROOT"


def refused(res: subprocess.CompletedProcess[str], tmp_path: Path, *needles: str) -> str:
    """Exit 2, one line on stderr holding ``needles``, and nothing written."""
    assert res.returncode == EXIT_USAGE, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.splitlines()
    assert len(lines) == 1, res.stderr
    line = lines[0]
    assert line.startswith("dnia: error: "), line
    for needle in needles:
        assert needle in line, line
    assert not (tmp_path / "out").exists()  # neither ROOT nor its parent was created
    return line


def assert_secret_nowhere(tmp_path: Path, secret: Path) -> None:
    for p in tmp_path.rglob("*"):
        if p.is_file() and not p.is_symlink() and p != secret:
            assert SECRET[:40] not in p.read_bytes(), p


def ingest_ok(src: Path, root: Path, *extra: str, umask: int = 0o022) -> None:
    res = dnia("ingest", str(src), "--to", str(root), "-j", "1", *extra, umask=umask)
    assert res.returncode == 0, (res.stdout, res.stderr)


def perm(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


# --- a link out of the source: /etc/shadow ---------------------------------------------------


@pytest.mark.parametrize("extra", [[], ["--follow-links"]], ids=["default", "follow-links"])
def test_a_clip_linked_to_a_private_file_outside_is_refused(tmp_path, extra):
    src = make_source(tmp_path)
    secret = make_secret(tmp_path)
    link = src / "audio" / "LU_001.wav"
    link.unlink()
    link.symlink_to(secret)
    res = dnia("ingest", str(src), "--to", str(root_of(tmp_path)), *extra)
    line = refused(res, tmp_path, "'audio/LU_001.wav'", repr(str(secret)), "outside")
    assert "even with --follow-links" in line
    assert_secret_nowhere(tmp_path, secret)
    assert SECRET[:40].decode() not in res.stdout + res.stderr


@pytest.mark.parametrize("extra", [[], ["--follow-links"]], ids=["default", "follow-links"])
def test_the_annotation_linked_outside_is_refused(tmp_path, extra):
    src = make_source(tmp_path)
    secret = make_secret(tmp_path)
    (src / "annotation.csv").unlink()
    (src / "annotation.csv").symlink_to(secret)
    res = dnia("ingest", str(src), "--to", str(root_of(tmp_path)), *extra)
    refused(res, tmp_path, "'annotation.csv'", repr(str(secret)), "outside")
    assert_secret_nowhere(tmp_path, secret)


@pytest.mark.parametrize("extra", [[], ["--follow-links"]], ids=["default", "follow-links"])
def test_a_folder_linked_outside_is_refused(tmp_path, extra):
    src = make_source(tmp_path)
    secret = make_secret(tmp_path)
    (src / "more").symlink_to(secret.parent, target_is_directory=True)
    res = dnia("ingest", str(src), "--to", str(root_of(tmp_path)), *extra)
    refused(res, tmp_path, "'more'", repr(str(secret.parent)), "outside")
    assert_secret_nowhere(tmp_path, secret)


def test_a_relative_link_climbing_out_is_refused(tmp_path):
    src = make_source(tmp_path)
    secret = make_secret(tmp_path)
    link = src / "audio" / "LU_001.wav"
    link.unlink()
    link.symlink_to(Path("..") / ".." / "etc" / "shadow")
    res = dnia("ingest", str(src), "--to", str(root_of(tmp_path)), "--follow-links")
    refused(res, tmp_path, "'audio/LU_001.wav'", repr(str(secret)), "outside")


# --- links inside the source -----------------------------------------------------------------


def test_a_clip_linked_inside_the_source(tmp_path):
    src = make_source(tmp_path)
    (src / "stash").mkdir()
    os.replace(src / "audio" / "LU_001.wav", src / "stash" / "LU_001.wav")
    (src / "audio" / "LU_001.wav").symlink_to(Path("..") / "stash" / "LU_001.wav")
    root = root_of(tmp_path)
    res = dnia("ingest", str(src), "--to", str(root))
    line = refused(res, tmp_path, "'audio/LU_001.wav' is a symbolic link", "--follow-links")
    assert "'../stash/LU_001.wav'" in line

    ingest_ok(src, root, "--follow-links")
    got = root / "audio" / "LU_001.wav"
    assert got.is_file() and not got.is_symlink()
    assert got.read_bytes() == (src / "stash" / "LU_001.wav").read_bytes()
    assert sorted(p.name for p in (root / "audio").iterdir()) == CLIPS
    assert not any(p.is_symlink() for p in root.rglob("*"))


def test_the_annotation_linked_inside_the_source(tmp_path):
    src = make_source(tmp_path)
    (src / "meta").mkdir()
    os.replace(src / "annotation.csv", src / "meta" / "annotation.csv")
    (src / "annotation.csv").symlink_to(Path("meta") / "annotation.csv")
    root = root_of(tmp_path)
    refused(dnia("ingest", str(src), "--to", str(root)), tmp_path, "'annotation.csv'")
    ingest_ok(src, root, "--follow-links")
    got = root / "annotation.csv"
    assert not got.is_symlink() and got.read_bytes() == (SAMPLE / "annotation.csv").read_bytes()


def test_a_folder_linked_inside_the_source_and_a_loop(tmp_path):
    src = make_source(tmp_path)
    os.rename(src / "audio", src / "store")
    (src / "audio").symlink_to("store", target_is_directory=True)
    (src / "loop").symlink_to(".", target_is_directory=True)  # a cycle must not hang
    (src / "store" / "back").symlink_to("..", target_is_directory=True)
    root = root_of(tmp_path)
    refused(dnia("ingest", str(src), "--to", str(root)), tmp_path, "'audio' is a symbolic link")
    ingest_ok(src, root, "--follow-links")
    assert sorted(p.name for p in (root / "audio").iterdir()) == CLIPS
    for name in CLIPS:
        got = root / "audio" / name
        assert not got.is_symlink() and got.read_bytes() == (SAMPLE / "audio" / name).read_bytes()


@pytest.mark.parametrize("extra", [[], ["--follow-links"]], ids=["default", "follow-links"])
def test_a_broken_link_is_refused(tmp_path, extra):
    src = make_source(tmp_path)
    (src / "audio" / "LU_003.wav").symlink_to(tmp_path / "gone.wav")
    res = dnia("ingest", str(src), "--to", str(root_of(tmp_path)), *extra)
    refused(res, tmp_path, "'audio/LU_003.wav' is a broken symbolic link")


@pytest.mark.parametrize("extra", [[], ["--follow-links"]], ids=["default", "follow-links"])
def test_a_loop_of_links_is_refused(tmp_path, extra):
    src = make_source(tmp_path)
    (src / "audio" / "a.wav").symlink_to("b.wav")
    (src / "audio" / "b.wav").symlink_to("a.wav")
    res = dnia("ingest", str(src), "--to", str(root_of(tmp_path)), *extra)
    refused(res, tmp_path, "'audio/a.wav' is a symbolic link loop")


def test_a_link_among_files_not_laid_out_is_refused_too(tmp_path):
    # Every link is refused by default, as in archives, not only those laid out.
    src = make_source(tmp_path)
    (src / "README.md").write_text("hi\n")
    (src / "NOTES.md").symlink_to("README.md")
    res = dnia("ingest", str(src), "--to", str(root_of(tmp_path)))
    refused(res, tmp_path, "'NOTES.md' is a symbolic link")


def test_source_itself_may_be_a_link(tmp_path):
    # The user names SOURCE; a link to it is followed, and "inside" means inside its target.
    src = make_source(tmp_path)
    (src / "stash").mkdir()
    os.replace(src / "audio" / "LU_002.wav", src / "stash" / "LU_002.wav")
    (src / "audio" / "LU_002.wav").symlink_to(src / "stash" / "LU_002.wav")  # absolute, inside
    alias = tmp_path / "alias"
    alias.symlink_to(src, target_is_directory=True)
    res = ingest(alias, tmp_path / "root", follow_links=True, show_progress=False)
    assert res.audio_files == 3
    assert (tmp_path / "root" / "audio" / "LU_002.wav").read_bytes() == (
        src / "stash" / "LU_002.wav"
    ).read_bytes()


def test_a_file_swapped_for_a_link_after_the_check_is_refused(tmp_path, monkeypatch):
    # Each file is opened without following a link and must be the file that was checked.
    src = make_source(tmp_path)
    secret = make_secret(tmp_path)
    real_plan = mod.plan_layout

    def plan_then_swap(*args, **kwargs):
        plan = real_plan(*args, **kwargs)
        victim = src / "audio" / "LU_002.wav"
        victim.unlink()
        victim.symlink_to(secret)
        return plan

    monkeypatch.setattr(mod, "plan_layout", plan_then_swap)
    with pytest.raises(IngestError, match=r"'audio/LU_002.wav' changed since it was checked"):
        ingest(src, root_of(tmp_path), show_progress=False)
    assert not (tmp_path / "out").exists()
    assert_secret_nowhere(tmp_path, secret)


# --- modes -----------------------------------------------------------------------------------


def test_modes_follow_the_umask_and_never_widen(tmp_path):
    src = make_source(tmp_path)
    (src / "audio" / "LU_002.wav").chmod(0o600)
    (src / "audio" / "VU_001.wav").chmod(0o640)
    root = root_of(tmp_path)
    ingest_ok(src, root, umask=0o022)
    assert perm(root) == 0o755
    assert perm(root / "audio") == 0o755
    assert perm(root.parent) == 0o755  # created for ROOT, with the umask too
    assert perm(root / "annotation.csv") == 0o644
    assert perm(root / "audio" / "LU_001.wav") == 0o644
    assert perm(root / "audio" / "LU_002.wav") == 0o600
    assert perm(root / "audio" / "VU_001.wav") == 0o640
    assert not list(tmp_path.glob("out/.dnia-ingest-*"))


def test_private_sources_stay_private(tmp_path):
    src = make_source(tmp_path)
    for p in [src / "annotation.csv", *(src / "audio").iterdir()]:
        p.chmod(0o600)
    root = root_of(tmp_path)
    ingest_ok(src, root, umask=0o022)
    for p in [root / "annotation.csv", *(root / "audio").iterdir()]:
        assert perm(p) & ~0o600 == 0, (p, oct(perm(p)))


def test_umask_077_gives_a_private_root(tmp_path):
    src = make_source(tmp_path)
    root = root_of(tmp_path)
    ingest_ok(src, root, umask=0o077)
    assert perm(root) == 0o700 and perm(root / "audio") == 0o700
    for p in [root / "annotation.csv", *(root / "audio").iterdir()]:
        assert perm(p) == 0o600, (p, oct(perm(p)))


def test_a_followed_link_gets_the_mode_of_its_target(tmp_path):
    src = make_source(tmp_path)
    (src / "stash").mkdir()
    os.replace(src / "audio" / "LU_001.wav", src / "stash" / "LU_001.wav")
    (src / "stash" / "LU_001.wav").chmod(0o600)
    (src / "audio" / "LU_001.wav").symlink_to(Path("..") / "stash" / "LU_001.wav")
    root = root_of(tmp_path)
    ingest_ok(src, root, "--follow-links", umask=0o022)
    assert perm(root / "audio" / "LU_001.wav") == 0o600


def test_replacing_a_root_keeps_the_modes_rules(tmp_path):
    # --force (and `dnia download`, which ingests into the root it made) stages inside ROOT.
    src = make_source(tmp_path)
    root = root_of(tmp_path)
    ingest_ok(src, root, umask=0o022)
    (src / "audio" / "LU_001.wav").chmod(0o600)
    ingest_ok(src, root, "--force", umask=0o022)
    assert perm(root / "audio") == 0o755
    assert perm(root / "audio" / "LU_001.wav") == 0o600
    assert perm(root / "audio" / "LU_002.wav") == 0o644


def test_archive_entries_are_never_wider_than_the_archive(tmp_path):
    ann = (SAMPLE / "annotation.csv").read_bytes()
    archive = make_zip(tmp_path / "a.zip", {"annotation.csv": ann, **clips(CLIPS, "audio/")})
    archive.chmod(0o644)
    root = root_of(tmp_path)
    ingest_ok(archive, root, umask=0o022)
    assert perm(root) == 0o755 and perm(root / "audio") == 0o755
    assert perm(root / "audio" / "LU_001.wav") == 0o644
    archive.chmod(0o600)
    ingest_ok(archive, tmp_path / "out" / "ROOT2", umask=0o022)
    assert perm(tmp_path / "out" / "ROOT2" / "audio" / "LU_001.wav") == 0o600
    assert perm(tmp_path / "out" / "ROOT2" / "annotation.csv") == 0o600


def test_annotation_option_is_never_wider_than_its_file(tmp_path):
    ann = tmp_path / "private.csv"
    shutil.copyfile(SAMPLE / "annotation.csv", ann)
    ann.chmod(0o600)
    archive = make_zip(tmp_path / "a.zip", clips(CLIPS, "audio/"))
    archive.chmod(0o644)
    root = root_of(tmp_path)
    ingest_ok(archive, root, "--annotation", str(ann), umask=0o022)
    assert perm(root / "annotation.csv") == 0o600
    assert perm(root / "audio" / "LU_001.wav") == 0o644


@pytest.mark.parametrize(
    ("umask", "folder", "file"),
    [(0o022, 0o755, 0o644), (0o077, 0o700, 0o600)],
    ids=["umask-022", "umask-077"],
)
def test_download_lays_out_a_root_with_the_umask(
    tmp_path, shared_dnia, monkeypatch, umask, folder, file
):
    # `dnia download --to` lays out its root through the same ingest code.
    for var in ("NO_PROXY", "no_proxy"):
        monkeypatch.setenv(var, "127.0.0.1,localhost")  # the server is never behind a proxy
    state, httpd = start()
    try:
        ann = (shared_dnia / "annotation.csv").read_bytes()
        serve(state, ANNOTATION_ROUTE, Served(ann, content_type="text/plain; charset=utf-8"))
        small = make_zip(tmp_path / "a.zip", clips(["LU_001.wav", "LU_002.wav"], "audio/"))
        drive_form_flow(
            state,
            "1s34hZIs_Pl6VYbfGHF0QAknF96dTO_zy",
            Served(
                small.read_bytes(),
                content_type="application/zip",
                disposition='attachment; filename="DNIA_audio.zip"',
            ),
        )
        root = tmp_path / "new" / "DNIA"
        base = ["--github-base", state.url(), "--drive-base", state.url(), "-j", "1"]
        res = dnia("download", *base, "--to", str(root), umask=umask)
        assert res.returncode == 0, (res.stdout, res.stderr)
    finally:
        httpd.shutdown()
        httpd.server_close()
    assert perm(root) == folder and perm(root / "audio") == folder
    assert perm(root.parent) == folder
    for p in [root / "annotation.csv", *(root / "audio").iterdir()]:
        assert perm(p) == file, (p, oct(perm(p)))


# --- archives keep refusing links, whatever --follow-links says ------------------------------


@pytest.mark.parametrize("extra", [[], ["--follow-links"]], ids=["default", "follow-links"])
def test_archives_with_a_link_are_refused(tmp_path, extra):
    ann = (SAMPLE / "annotation.csv").read_bytes()
    files = {"annotation.csv": ann, **clips(CLIPS[1:], "audio/")}
    zipped = make_zip(
        tmp_path / "a.zip",
        {**files, "audio/LU_001.wav": b"../../etc/shadow"},
        modes={"audio/LU_001.wav": stat.S_IFLNK | 0o777},
    )
    res = dnia("ingest", str(zipped), "--to", str(root_of(tmp_path)), *extra)
    refused(res, tmp_path, "entry 'audio/LU_001.wav' is a symbolic link")
    tarred = make_tar(
        tmp_path / "a.tar.gz",
        files,
        special=[tar_member("audio/LU_001.wav", tarfile.SYMTYPE, "/etc/shadow")],
    )
    res = dnia("ingest", str(tarred), "--to", str(root_of(tmp_path)), *extra)
    refused(res, tmp_path, "entry 'audio/LU_001.wav' is a symbolic link (to '/etc/shadow')")


def test_help_documents_follow_links():
    res = dnia("ingest", "--help")
    assert res.returncode == 0
    text = " ".join(res.stdout.split())
    assert "--follow-links" in text
    assert "lies inside SOURCE" in text
