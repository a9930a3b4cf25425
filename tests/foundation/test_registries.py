"""The tables of backends, formats and commands: one "module:attr" loader, one "did you mean"
message, and the lists written in docstrings kept true to the tables."""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner

import dnia.align
import dnia.eval.scorers
import dnia.export
from dnia.align.registry import ALIGNER_TABLE, get_aligner
from dnia.cli import COMMANDS, main
from dnia.errors import DniaError
from dnia.eval.scorers import GENERATORS, SCORERS, parse_spec
from dnia.export import FORMATS
from dnia.lazy import load_target, unknown_name


def test_every_entry_of_every_table_loads() -> None:
    for entry in ALIGNER_TABLE.values():
        assert isinstance(entry.load(), type)
    for fmt in FORMATS.values():
        assert callable(fmt.function())
    for backend in [*SCORERS.values(), *GENERATORS.values()]:
        assert callable(backend.resolve())
    for module, attr, _ in COMMANDS.values():
        assert load_target(f"{module}:{attr}").name  # a click command


def test_load_target_follows_a_dotted_attribute_and_refuses_a_bare_name() -> None:
    assert load_target("dnia.eval.scorers.hf.scorer:HfScorer.from_pretrained").__name__ == (
        "from_pretrained"
    )
    with pytest.raises(ValueError, match="expected 'module:attr'"):
        load_target("dnia.eval.scorers.hf.scorer.HfScorer")


@pytest.mark.parametrize(
    ("call", "hint"),
    [
        (lambda: get_aligner("whisperz"), "did you mean 'whisperx'?"),
        (lambda: get_aligner("faster_whisper"), "did you mean 'faster-whisper'?"),
        (lambda: parse_spec("openia:gpt-4o"), "did you mean 'openai'?"),
        (lambda: dnia.export.export("R", "lmeval", "O"), "did you mean 'lm-eval'?"),
    ],
)
def test_an_unknown_name_gets_the_closest_one_and_the_list(call, hint) -> None:
    with pytest.raises(DniaError, match="expected one of") as exc:
        call()
    assert hint in str(exc.value)


def test_a_name_close_to_nothing_gets_the_list_only() -> None:
    line = unknown_name("aligner", "zzzz", ALIGNER_TABLE)
    assert "did you mean" not in line and line.endswith(", ".join(ALIGNER_TABLE))


def test_the_cli_names_the_closest_command() -> None:
    res = CliRunner().invoke(main, ["precompute-cue"])
    assert res.exit_code == 2
    assert "did you mean 'precompute-cues'?" in res.output


def _listed(doc: str) -> set[str]:
    return set(re.findall(r"``([a-z][a-z0-9-]*)(?::[A-Z_]+)?``", doc))


@pytest.mark.parametrize(
    ("module", "names"),
    [
        (dnia.align, lambda: set(ALIGNER_TABLE)),
        (dnia.export, lambda: set(FORMATS)),
        (dnia.eval.scorers, lambda: set(SCORERS) | set(GENERATORS)),
    ],
)
def test_the_backends_a_docstring_lists_are_the_tables(module, names) -> None:
    """Each package's docstring names every entry of its table (align's omitted whisper-words)."""
    missing = names() - _listed(module.__doc__ or "")
    assert missing == set(), f"{module.__name__}'s docstring does not list {sorted(missing)}"
