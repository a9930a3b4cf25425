"""What a command is given is checked before it starts: input files and numbers.

Every input option (found in the guard's table, which the walk in
``test_every_output_option.py`` keeps complete) refuses a FIFO and a device
with one line naming the file, instead of hanging or reading forever; a text
input that is not UTF-8 gets one line too.  Every float option of every
command, found by its click type, refuses ``nan`` and the infinities.
"""

from __future__ import annotations

import os
from pathlib import Path

import click
import pytest

from dnia.cli import main
from dnia.cli.guard import COMMAND_PATHS
from tests.safety.conftest import copy_sample, dnia, one_line_error, tree
from tests.safety.test_every_output_option import commands

#: A least invocation of each command with inputs; IN is the input under test.
INPUTS: dict[tuple[str, str], list[str]] = {
    ("validate", "manifest_path"): ["validate", "ROOT", "--manifest", "IN"],
    ("export", "votes_path"): [
        "export",
        "ROOT",
        "--format",
        "csv",
        "--out",
        "OUT",
        "--votes",
        "IN",
    ],
    ("ingest", "source"): ["ingest", "IN", "--to", "OUT"],
    ("ingest", "annotation"): ["ingest", "ROOT/audio", "--annotation", "IN", "--to", "OUT"],
    ("eval run", "votes"): [
        "eval",
        "ROOT",
        "-m",
        "baseline:always-A",
        "--out",
        "OUT",
        "--votes",
        "IN",
    ],
    ("eval grid", "votes"): [
        "eval",
        "grid",
        "ROOT",
        "-m",
        "baseline:always-A",
        "--out",
        "OUT",
        "--votes",
        "IN",
    ],
    ("annotate serve", "instructions"): [
        "annotate",
        "serve",
        "ROOT",
        "--host",
        "203.0.113.7",
        "--instructions",
        "IN",
    ],
    ("decide", "audio"): [
        "decide",
        "IN",
        "--choices",
        "a|b|c|d|Ask another person near you for direction",
    ],
}


def test_every_input_of_the_table_has_a_least_invocation() -> None:
    table = {(name, r) for name, spec in COMMAND_PATHS.items() for r in spec.reads if "/" not in r}
    assert table == set(INPUTS)


@pytest.fixture
def root(tmp_path: Path) -> Path:
    return copy_sample(tmp_path / "ROOT", clips=2)


def _argv(key: tuple[str, str], root: Path, given: Path, out: Path) -> list[str]:
    fill = {"ROOT": str(root), "IN": str(given), "OUT": str(out)}
    return [fill.get(a, a.replace("ROOT", str(root))) for a in INPUTS[key]]


@pytest.mark.parametrize("key", sorted(INPUTS), ids=" ".join)
@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_a_fifo_or_a_device_as_input_is_refused_naming_it(root, tmp_path, key, kind) -> None:
    if kind == "fifo":
        given = tmp_path / "named.pipe"
        os.mkfifo(given)
        what = "a FIFO"
    else:
        given = Path("/dev/zero")
        what = "a character device"
    before = tree(root)
    proc = dnia(*_argv(key, root, given, tmp_path / "out"), timeout=60)
    one_line_error(proc, str(given), what)
    assert tree(root) == before and not (tmp_path / "out").exists()


TEXT_INPUTS = sorted(
    (name, t) for name, spec in COMMAND_PATHS.items() for t in spec.text if (name, t) in INPUTS
)


@pytest.mark.parametrize("key", TEXT_INPUTS, ids=" ".join)
def test_a_text_input_that_is_not_utf8_is_one_line(root, tmp_path, key) -> None:
    given = tmp_path / "latin1.txt"
    given.write_bytes("clip_id,annotator,choice\nLU_001,Zoë,B\n".encode("latin-1"))
    proc = dnia(*_argv(key, root, given, tmp_path / "out"), timeout=60)
    line = one_line_error(proc, str(given), "not UTF-8")
    assert "line 2" in line


def float_options() -> list[tuple[str, str]]:
    """(command, option) of every float option of every command, found by type."""
    found = []
    for name, cmd in commands(main):
        for p in cmd.params:
            if isinstance(p, click.Option) and isinstance(p.type, click.types.FloatParamType):
                found.append((name, next(o for o in p.opts if o.startswith("--"))))
    return found


#: A least invocation of each command that has a float option.
FLOAT_BASE: dict[str, list[str]] = {
    "normalise": ["normalise", "ROOT", "--dry-run"],
    "precompute-cues": ["precompute-cues", "ROOT"],
    "options": ["options", "ROOT", "--generator", "hf:smollm2"],
    "download": ["download", "--annotation-only", "--to", "OUT"],
    "ingest": ["ingest", "ROOT", "--to", "OUT"],
    "annotate serve": ["annotate", "serve", "ROOT", "--host", "203.0.113.7"],
    "transcribe": ["transcribe", "ROOT"],
    "decide": ["decide", "ROOT/annotation.csv", "--choices", "a|b|c|d|e"],
    "eval run": [
        "eval",
        "ROOT",
        "-m",
        "baseline:always-A",
        "--out",
        "OUT",
        "--scoring",
        "sample:2",
    ],
    "eval grid": [
        "eval",
        "grid",
        "ROOT",
        "-m",
        "baseline:always-A",
        "--out",
        "OUT",
        "--scoring",
        "sample:2",
    ],
}


def test_float_options_are_all_known() -> None:
    assert {name for name, _ in float_options()} == set(FLOAT_BASE)


@pytest.mark.parametrize("command,option", float_options())
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "NaN"])
def test_a_float_option_refuses_what_is_not_finite(root, tmp_path, command, option, value):
    before = tree(root)
    argv = [
        a.replace("ROOT", str(root)).replace("OUT", str(tmp_path / "out"))
        for a in FLOAT_BASE[command]
    ]
    proc = dnia(*argv, f"{option}={value}", timeout=60)
    line = one_line_error(proc, option)
    assert "finite" in line or "range" in line, line
    assert tree(root) == before and not (tmp_path / "out").exists()


@pytest.mark.parametrize("mode", ["cues{l=nan,p=300}", "cues{l=0.05,p=inf}", "cues{l=-inf,p=3}"])
def test_numbers_inside_a_mode_must_be_finite_too(root, tmp_path, mode) -> None:
    out = tmp_path / "ev"
    proc = dnia("eval", str(root), "-m", "baseline:always-A", "--out", str(out), "--modes", mode)
    one_line_error(proc, mode, "finite")
    assert not out.exists()
