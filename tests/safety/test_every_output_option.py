"""The output rule cannot be skipped: every path option of every command, found by its type.

The test walks dnia's click tree and finds each command's path parameters by
their click type (``click.Path``, ``click.File``, and the ``--db`` URL type),
never by name.  Each must be classified in :data:`dnia.cli.guard.COMMAND_PATHS`
(a root, an output, or an input), the one table the code runs.  Then every
output option of every command is run against every protected path of a
furnished root: exit 2, one line, and the same bytes of every file before
and after, except where the path lies in the command's documented destination
(the table's ``allowed``).  A command added with a path option but without a
row fails the first test; one that forgets to check its outputs fails the second.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from dnia.annotate.store import VoteStore
from dnia.cli import main
from dnia.cli.guard import COMMAND_PATHS, DatabaseUrl, Output, Paths
from tests.safety.conftest import copy_sample, dnia, tree

#: Types by which a parameter names a path (or a database holding one).
PATH_TYPES = (click.Path, click.File, DatabaseUrl)


def commands(
    group: click.Group, prefix: tuple[str, ...] = ()
) -> Iterator[tuple[str, click.Command]]:
    """Every leaf command under ``group`` as (its path below dnia, the command)."""
    ctx = click.Context(group)
    for name in group.list_commands(ctx):
        cmd = group.get_command(ctx, name)
        assert cmd is not None, name
        if isinstance(cmd, click.Group):
            yield from commands(cmd, (*prefix, name))
        else:
            yield " ".join((*prefix, name)), cmd


def path_params(cmd: click.Command) -> set[str]:
    """The parameters of ``cmd`` that name a path, by type."""
    return {p.name for p in cmd.params if isinstance(p.type, PATH_TYPES) and p.name}


def classified(spec: Paths) -> set[str]:
    """The parameters a table row names."""
    reads = {r.partition("/")[0] for r in spec.reads}
    return set(spec.roots) | {o.param for o in spec.outputs} | reads


def unclassified(group: click.Group, table: dict[str, Paths]) -> list[str]:
    """Path parameters the table misses, and rows naming parameters a command lacks."""
    problems = []
    seen = set()
    for name, cmd in commands(group):
        seen.add(name)
        params = path_params(cmd)
        spec = table.get(name)
        if spec is None:
            if params:
                problems.append(f"{name}: path parameters {sorted(params)} but no row")
            continue
        every = {p.name for p in cmd.params}
        for p in sorted(params - classified(spec)):
            problems.append(f"{name}: {p} is not in its row (an output, an input or a root?)")
        for p in sorted(classified(spec) - every):
            problems.append(f"{name}: its row names {p}, which the command does not have")
    problems += [f"{name}: a row for no command" for name in sorted(set(table) - seen)]
    return problems


def test_every_path_option_of_every_command_is_in_the_table() -> None:
    assert unclassified(main, COMMAND_PATHS) == []


def test_a_new_command_with_an_unlisted_path_option_fails_the_walk() -> None:
    @click.group()
    def group() -> None: ...

    @group.command("new")
    @click.argument("root", type=click.Path())
    @click.option("--report", type=click.Path())
    @click.option("--store", type=DatabaseUrl())
    def new(root: str, report: str, store: str) -> None: ...

    assert unclassified(group, {}) == [
        "new: path parameters ['report', 'root', 'store'] but no row"
    ]
    missing = unclassified(group, {"new": Paths(outputs=(Output("report"),))})
    assert missing == ["new: store is not in its row (an output, an input or a root?)"]


# --- every output against every protected path ----------------------------------------------

#: What a root may hold that no output may touch (relative to ROOT); "." is the root itself
#: and ".." the folder holding it.
PROTECTED = [
    ".",
    "..",
    "annotation.csv",
    ".annotation-history",
    ".annotation-history/annotation-2026-01-01T00-00-00Z.csv",
    "audio",
    "audio/LU_001.wav",
    ".originals",
    ".originals/audio/LU_001.wav",
    "derived",
    "derived/words.parquet",
    "votes",
    "votes/votes.sqlite",
    "data_manifest.csv",
    ".dnia.lock",
    ".dnia-output.json",
]

#: A host nothing here listens on (TEST-NET-3): a serve that got past the guard fails to bind.
_NO_HOST = "203.0.113.7"

#: A least invocation of each command with outputs; OUT_ARG is replaced by the option under test.
BASE: dict[str, list[str]] = {
    "validate": ["validate", "ROOT", "-j", "1"],
    "manifest": ["manifest", "ROOT", "-j", "1"],
    "normalise": ["normalise", "ROOT", "-j", "1", "--dry-run"],
    "transcribe": ["transcribe", "ROOT", "-j", "1"],
    "options": ["options", "ROOT", "--generator", "hf:smollm2"],
    "plot": ["plot", "ROOT", "LU_001", "-o", "OUTSIDE/p.png"],
    "export": ["export", "ROOT", "--format", "csv", "--force", "--out", "OUTSIDE/x"],
    "download": ["download", "--annotation-only", "--to", "OUTSIDE/d"],
    "ingest": ["ingest", "SRC", "--to", "OUTSIDE/i"],
    "eval run": ["eval", "run", "ROOT", "-m", "baseline:always-A", "--out", "OUTSIDE/ev"],
    "eval grid": ["eval", "grid", "ROOT", "-m", "baseline:always-A", "--out", "OUTSIDE/eg"],
    "eval report": ["eval", "report", "OUTSIDE/ev"],
    "annotate invite": ["annotate", "invite", "ROOT", "newcomer"],
    "annotate annotators": ["annotate", "annotators", "ROOT", "--revoke", "listener"],
    "annotate serve": ["annotate", "serve", "ROOT", "--host", _NO_HOST],
    "annotate export": ["annotate", "export", "ROOT", "--out", "OUTSIDE/v.csv", "--force"],
    "annotate stats": ["annotate", "stats", "ROOT"],
    "demo": ["demo", "--no-model"],
}


def _furnish(root: Path) -> Path:
    """Everything a root may hold: history, originals, a study's votes, a manifest."""
    (root / ".annotation-history").mkdir()
    shutil.copy2(root / "annotation.csv", root / PROTECTED[4])
    (root / ".originals" / "audio").mkdir(parents=True)
    shutil.copy2(root / "audio" / "LU_001.wav", root / ".originals" / "audio" / "LU_001.wav")
    store = VoteStore.for_root(root)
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
    assert dnia("manifest", str(root), "-j", "1").returncode == 0
    return root


@pytest.fixture(scope="module")
def place(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("every-output")
    root = _furnish(copy_sample(base / "ROOT"))
    outside = base / "OUTSIDE"
    outside.mkdir()
    (outside / "mine.txt").write_text("the user's own file\n")
    src = copy_sample(base / "SRC", clips=2)
    return {"ROOT": root, "OUTSIDE": outside, "SRC": src}


def _value(out: Output, path: Path) -> str:
    return f"sqlite:///{path}" if out.url else str(path)


def _argv(name: str, out: Output, value: str, place: dict[str, Path]) -> list[str]:
    """The command's least invocation with ``out``'s option set to ``value``."""
    cmd = dict(commands(main))[name]
    param = next(p for p in cmd.params if p.name == out.param)
    flags = [o for o in param.opts if o.startswith("-")]
    args = list(BASE[name])
    for i, a in enumerate(args):
        if a in flags:  # the base gives this option already: replace its value
            args[i + 1] = value
            break
    else:
        args += [flags[0], value]
    return [_placed(a, place) for a in args]


def _placed(arg: str, place: dict[str, Path]) -> str:
    """``arg`` with a leading ROOT, OUTSIDE or SRC replaced by that folder."""
    head, sep, rest = arg.partition("/")
    if head in place:
        return str(place[head] / rest) if sep else str(place[head])
    return arg


def _cases() -> Iterator[tuple[str, Output, str]]:
    for name, spec in COMMAND_PATHS.items():
        for out in spec.outputs:
            for rel in PROTECTED:
                yield name, out, rel


def _allowed(out: Output, rel: str) -> bool:
    """Whether ``rel`` lies in a documented destination of the output."""
    return any(rel == a or rel.startswith(a + "/") for a in out.allowed)


def test_every_command_with_outputs_has_a_least_invocation() -> None:
    assert {n for n, s in COMMAND_PATHS.items() if s.outputs} == set(BASE)


@pytest.mark.parametrize(
    "name,out,rel",
    [c for c in _cases() if not _allowed(c[1], c[2])],
    ids=lambda v: v if isinstance(v, str) else getattr(v, "param", None),
)
def test_every_output_refuses_every_protected_path(name, out, rel, place) -> None:
    root = place["ROOT"]
    before, outside = tree(root), tree(place["OUTSIDE"])
    target = (root / rel).resolve() if rel == ".." else root / rel
    argv = _argv(name, out, _value(out, target), place)
    result = CliRunner().invoke(main, argv, catch_exceptions=False)
    lines = result.stderr.strip().splitlines()
    assert result.exit_code == 2, (argv, result.output)
    assert len(lines) == 1 and lines[0].startswith("dnia: error: "), (argv, result.stderr)
    assert tree(root) == before, argv
    assert tree(place["OUTSIDE"]) == outside, argv
