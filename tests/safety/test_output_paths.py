"""The output path rule: no ``--out``, ``--json``, ``-o`` lands on what a root holds or a command reads.

Every example of the issue that lost data, run as written, plus variants
through links, ``..`` and hard links; then a property test over random
layouts of root and output paths: no command removes or changes a byte the
root held, except its own documented output.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dnia.annotate.store import VoteStore
from dnia.cli import main
from tests.safety.conftest import copy_sample, dnia, one_line_error, tree


def _furnish(root: Path) -> Path:
    """Give the root everything a root may hold: originals, votes, a manifest."""
    (root / ".originals" / "audio").mkdir(parents=True)
    shutil.copy2(root / "audio" / "LU_001.wav", root / ".originals" / "audio" / "LU_001.wav")
    store = VoteStore.for_root(root)  # a real study's only copy: one listener, one vote
    person = store.annotator(store.invite("listener"))
    assert person is not None
    store.cast(
        person.id,
        "LU_001",
        "B",
        shown_order="ABCDE",
        listened_s=9.0,
        seconds_to_vote=12.0,
        settings={},
    )
    store.close()
    proc = dnia("manifest", str(root), "-j", "1")
    assert proc.returncode == 0, proc.stderr
    return root


@pytest.fixture
def full_root(root: Path) -> Path:
    return _furnish(root)


ISSUE_EXAMPLES = [
    ["export", "ROOT", "--format", "csv", "--out", "ROOT/audio", "--force"],
    ["export", "ROOT", "--format", "csv", "--out", "ROOT/.originals", "--force"],
    ["validate", "ROOT", "--json", "ROOT/annotation.csv"],
    ["normalise", "ROOT", "--dry-run", "--json", "ROOT/audio/LU_002.wav"],
    ["manifest", "ROOT", "--out", "ROOT/audio/LU_001.wav"],
    ["plot", "ROOT", "LU_003", "-o", "ROOT/audio/LU_003.wav"],
]

VARIANTS = [
    ["export", "ROOT", "--format", "hf", "--out", "ROOT/derived", "--force"],
    ["export", "ROOT", "--format", "jsonl", "--out", "ROOT/votes", "--force"],
    ["export", "ROOT", "--format", "lhotse", "--out", "ROOT/audio/sub", "--force"],
    ["export", "ROOT", "--format", "lm-eval", "--out", "ROOT", "--force"],
    ["export", "ROOT", "--format", "csv", "--out", "PARENT", "--force"],
    ["export", "ROOT", "--format", "csv", "--out", "ROOT/data_manifest.csv", "--force"],
    ["validate", "ROOT", "--json", "ROOT/data_manifest.csv"],
    ["validate", "ROOT", "--json", "ROOT/derived/cues.parquet"],
    ["validate", "ROOT", "--json", "ROOT/.originals/audio/LU_001.wav"],
    ["validate", "ROOT", "--json", "ROOT/audio/../annotation.csv"],
    ["normalise", "ROOT", "--out", "ROOT/derived"],
    ["normalise", "ROOT", "--out", "PARENT"],
    ["normalise", "ROOT", "--in-place", "--json", "ROOT/votes/votes.sqlite"],
    ["manifest", "ROOT", "--out", "ROOT/annotation.csv"],
    ["manifest", "ROOT", "--out", "ROOT/derived/words.parquet"],
    ["plot", "ROOT", "LU_003", "-o", "ROOT/derived/frames.parquet"],
    ["eval", "ROOT", "--model", "baseline:always-A", "--out", "ROOT/derived"],
    ["eval", "ROOT", "--model", "baseline:always-A", "--out", "ROOT/audio"],
    ["eval", "ROOT", "--model", "baseline:always-A", "--out", "PARENT"],
]


def _expand(args: list[str], root: Path) -> list[str]:
    return [
        a.replace("ROOT", str(root))
        if a.startswith("ROOT")
        else a.replace("PARENT", str(root.parent))
        for a in args
    ]


@pytest.mark.parametrize("args", ISSUE_EXAMPLES + VARIANTS, ids=lambda a: " ".join(a))
def test_an_output_over_the_root_is_refused_and_no_byte_changes(full_root: Path, args) -> None:
    before = tree(full_root)
    proc = dnia(*_expand(args, full_root), cwd=full_root.parent)
    line = one_line_error(proc)
    # The message names the path the user gave and says what it would hit.
    assert any(w in line for w in ("is ", "lies inside", "holds")), line
    assert tree(full_root) == before


def test_links_and_second_names_of_inputs_are_caught(full_root: Path, tmp_path: Path) -> None:
    before = tree(full_root)
    (tmp_path / "to_audio").symlink_to(full_root / "audio", target_is_directory=True)
    (tmp_path / "to_annotation.json").symlink_to(full_root / "annotation.csv")
    os.link(full_root / "data_manifest.csv", tmp_path / "hard.json")
    cases = [
        [
            "export",
            str(full_root),
            "--format",
            "csv",
            "--out",
            str(tmp_path / "to_audio"),
            "--force",
        ],
        ["validate", str(full_root), "--json", str(tmp_path / "to_annotation.json")],
        ["validate", str(full_root), "--json", str(tmp_path / "hard.json")],
        ["plot", str(full_root), "LU_001", "-o", str(tmp_path / "to_audio" / "LU_001.wav")],
    ]
    for args in cases:
        one_line_error(dnia(*args))
    assert tree(full_root) == before


def test_files_the_command_reads_are_protected_too(full_root: Path, tmp_path: Path) -> None:
    manifest = tmp_path / "release_manifest.csv"
    shutil.copy2(full_root / "data_manifest.csv", manifest)
    kept = manifest.read_bytes()
    one_line_error(
        dnia("validate", str(full_root), "--manifest", str(manifest), "--json", str(manifest)),
        str(manifest),
    )
    votes_dir = tmp_path / "mine"
    votes_dir.mkdir()
    (votes_dir / "votes.csv").write_text("clip_id,annotator,choice\nLU_001,a,B\n")
    args = ["export", str(full_root), "--format", "jsonl", "--votes", str(votes_dir / "votes.csv")]
    one_line_error(dnia(*args, "--out", str(votes_dir), "--force"), "votes.csv")
    assert manifest.read_bytes() == kept and (votes_dir / "votes.csv").is_file()


def test_documented_destinations_and_new_folders_inside_the_root_are_allowed(
    full_root: Path,
) -> None:
    before = tree(full_root)
    proc = dnia(
        "export", str(full_root), "--format", "hf", "--out", str(full_root / "exports" / "hf")
    )
    assert proc.returncode == 0, proc.stderr
    proc = dnia("manifest", str(full_root), "--out", str(full_root / "data_manifest.csv"))
    assert proc.returncode == 0, proc.stderr
    proc = dnia(
        "normalise", str(full_root), "--dry-run", "--json", str(full_root / "plan.json"), "-j", "1"
    )
    assert proc.returncode == 0, proc.stderr
    after = tree(full_root)
    new = {k for k in after if k not in before}
    assert {k.split(os.sep)[0] for k in new} == {"exports", "plan.json"}
    assert not (full_root / ".dnia.lock").exists()
    assert {k: after[k] for k in before} == before  # nothing the root held changed


# --- the property: random layouts of root and output paths -----------------------------------

#: Where an output may point, relative to the root ("OUTSIDE" is a sibling folder).
SPOTS = [
    "annotation.csv",
    "audio",
    "audio/LU_001.wav",
    "audio/new.wav",
    "audio/sub",
    ".originals",
    ".originals/audio/LU_001.wav",
    "derived",
    "derived/cues.parquet",
    "derived/new",
    "votes",
    "votes/votes.sqlite",
    "data_manifest.csv",
    ".",
    "..",
    "exports/x",
    "report.json",
    "../OUTSIDE/x",
    "../OUTSIDE",
]

#: Command templates; OUT is the output under test.  (documented output, relative to ROOT)
COMMANDS = [
    (["validate", "ROOT", "-j", "1", "--json", "OUT"], None),
    (["manifest", "ROOT", "-j", "1", "--out", "OUT"], "data_manifest.csv"),
    (["export", "ROOT", "-j", "1", "--format", "jsonl", "--out", "OUT"], None),
    (["export", "ROOT", "-j", "1", "--format", "csv", "--out", "OUT", "--force"], None),
    (["normalise", "ROOT", "-j", "1", "--dry-run", "--json", "OUT"], None),
    (["normalise", "ROOT", "-j", "1", "--out", "OUT"], None),
    (["plot", "ROOT", "LU_001", "-o", "OUT"], None),
]

_BASE: dict[str, Path] = {}


def _base_root() -> Path:
    """One furnished two-clip root per test session, copied for every example."""
    if "root" not in _BASE:
        base = Path(tempfile.mkdtemp(prefix="dnia-paths-base-"))
        _BASE["root"] = _furnish(copy_sample(base / "ROOT", clips=2))
    return _BASE["root"]


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    spot=st.sampled_from(SPOTS),
    via=st.sampled_from(["direct", "link", "dotdot"]),
    command=st.sampled_from(COMMANDS),
)
def test_no_command_changes_a_byte_the_root_held(spot: str, via: str, command) -> None:
    work = Path(tempfile.mkdtemp(prefix="dnia-paths-"))
    try:
        root = work / "ROOT"
        shutil.copytree(_base_root(), root, symlinks=True)
        (work / "OUTSIDE").mkdir()
        (work / "OUTSIDE" / "mine.txt").write_text("the user's own file")
        target = root / spot
        if via == "link":
            link = work / "LINK"
            link.symlink_to(target.resolve(), target_is_directory=target.is_dir())
            out = str(link)
        elif via == "dotdot":
            out = str(root / "audio" / ".." / spot)
        else:
            out = str(target)
        args, documented = command
        before = tree(root)
        outside = tree(work / "OUTSIDE")
        argv = [a.replace("ROOT", str(root)).replace("OUT", out) for a in args]
        result = CliRunner().invoke(main, argv, catch_exceptions=False)
        assert result.exit_code in (0, 1, 2), result.output
        after = tree(root)
        for rel, content in before.items():
            if documented is not None and rel == documented:
                continue
            assert after.get(rel) == content, (argv, rel, result.output)
        # --force never removes a folder the command did not write.
        assert tree(work / "OUTSIDE").items() >= outside.items(), (argv, result.output)
    finally:
        shutil.rmtree(work, ignore_errors=True)


def test_another_root_and_folders_of_the_user_are_guarded_too(full_root: Path, tmp_path: Path):
    # A second copy of the release beside the first: an export may not land in its audio,
    # and a demo may not overwrite a folder of the user's that holds a root named 'sample'.
    other = copy_sample(tmp_path / "OTHER")
    mine = tmp_path / "mine"
    copy_sample(mine / "sample")
    before = tree(other), tree(mine)
    one_line_error(
        dnia("export", str(full_root), "--format", "csv", "--out", str(other / "audio" / "x")),
        "lies inside",
    )
    one_line_error(dnia("demo", "--out", str(mine), "--no-model"), "no 'dnia demo' folder")
    ev = tmp_path / "ev"
    proc = dnia("eval", str(full_root), "--model", "baseline:always-A", "--out", str(ev))
    assert proc.returncode == 0, proc.stderr
    one_line_error(
        dnia("eval", "report", str(ev), "--out", str(other / "derived" / "r")), "lies inside"
    )
    one_line_error(dnia("eval", "report", str(ev), "--out", str(ev / "results")), "is ")
    assert (tree(other), tree(mine)) == before


def test_ingest_force_replaces_only_a_root_dnia_laid_out(root: Path, tmp_path: Path) -> None:
    src = copy_sample(tmp_path / "SRC", clips=3)
    before = tree(root)
    line = one_line_error(dnia("ingest", str(src), "--to", str(root), "--force"))
    assert "neither 'dnia ingest' nor 'dnia download'" in line
    one_line_error(dnia("ingest", str(src), "--to", str(root / "audio" / "new")), "lies inside")
    assert tree(root) == before
    new = tmp_path / "NEW"
    assert dnia("ingest", str(src), "--to", str(new)).returncode == 0
    again = dnia("ingest", str(src), "--to", str(new), "--force")
    assert again.returncode == 0, again.stderr


@pytest.mark.parametrize(
    "umask,folder_mode,file_mode", [(0o022, 0o755, 0o644), (0o077, 0o700, 0o600)]
)
def test_export_folders_get_the_users_umask(root, tmp_path, umask, folder_mode, file_mode):
    out = tmp_path / "hf"
    proc = dnia(
        "export",
        str(root),
        "--format",
        "csv",
        "--out",
        str(out),
        preexec_fn=lambda: os.umask(umask),
    )
    assert proc.returncode == 0, proc.stderr
    assert out.stat().st_mode & 0o777 == folder_mode
    for p in out.iterdir():
        assert p.stat().st_mode & 0o777 == file_mode, p
