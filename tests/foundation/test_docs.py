"""docs/commands.md and docs/tables.md are what scripts/make_docs.py writes from the code."""

from __future__ import annotations

import pytest

from tests.synth import REPO, load_script


@pytest.fixture(scope="module")
def make_docs():
    return load_script("make_docs")


@pytest.mark.parametrize("name", ["commands", "tables"])
def test_the_docs_match_the_code(make_docs, name: str) -> None:
    text = getattr(make_docs, f"{name}_md")()
    on_disk = (REPO / "docs" / f"{name}.md").read_text(encoding="utf-8")
    assert on_disk == text, f"docs/{name}.md is stale: run python scripts/make_docs.py"


def test_every_command_and_table_is_documented(make_docs) -> None:
    from dnia.cli import COMMANDS
    from dnia.schema import SCHEMAS

    commands = make_docs.commands_md()
    for name in COMMANDS:
        assert f"## `dnia {name}`" in commands
    assert "## `dnia eval report`" in commands
    tables = make_docs.tables_md()
    for name, schema in SCHEMAS.items():
        assert f"## `{name}`" in tables
        for field in schema:
            assert f"| `{field.name}` |" in tables
