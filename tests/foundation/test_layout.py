"""The package's shape, checked so that it stays as docs/architecture.md draws it.

Layers import downwards only; no function is over 100 lines; a module over 500
lines says why at its top; an import inside a function says why it is deferred.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import dnia

PACKAGE = Path(dnia.__file__).resolve().parent

#: Each top-level module or subpackage of dnia, by layer (docs/architecture.md, "Layers").
#: A module may import from its own layer and the layers below it, never above.
LAYERS: tuple[tuple[str, ...], ...] = (
    (
        "errors",
        "vocabulary",
        "fsutil",
        "paths",
        "lock",
        "parallel",
        "lazy",
        "stages",
        "progress",
        "cluster",
        "cluster_watch",
        "cue_kinds",
    ),
    ("sources", "schema", "tables", "findings", "outputs", "history"),
    ("root", "labels", "store", "vote_files", "voted_clips"),
    ("audio", "manifest"),
    ("validate", "normalise", "align", "transcribe", "download", "ingest"),
    ("cues", "clips_table", "split"),
    ("prompting", "annotate"),
    ("loader", "export"),
    ("eval", "decision"),
    ("cli", "__main__"),
)
LAYER_OF = {name: i for i, names in enumerate(LAYERS) for name in names}

#: The parts of ``dnia.eval`` by layer (docs/architecture.md, "Inside eval/"): the metrics
#: and results file at the bottom, then scorers, the generation stages, stage 1
#: (``options``), a run, and the report of a run's results on top.
EVAL_LAYERS: tuple[tuple[str, ...], ...] = (
    (
        "metrics",
        "calibration",
        "append_log",
        "results",
        "permutation",
        "answer_parser",
        "sampling",
        "shards",
    ),
    ("gencache", "scorers"),
    ("attack", "reasoning"),
    ("options",),
    ("run",),
    ("report",),
)
EVAL_LAYER_OF = {name: i for i, names in enumerate(EVAL_LAYERS) for name in names}

MAX_FUNCTION_LINES = 100
MAX_MODULE_LINES = 500
LONG_MODULE_REASON = "over 500 lines because"
DEFERRED_REASON = re.compile(r"#\s*(deferred|cycle)\b")


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def _part(path: Path) -> str:
    """The top-level module or subpackage ``path`` belongs to (``dnia`` for the package root)."""
    rel = path.relative_to(PACKAGE)
    return rel.parts[0].removesuffix(".py") if rel.parts[0] != "__init__.py" else "dnia"


def _imported_parts(node: ast.AST) -> list[tuple[int, str]]:
    """(line, top-level dnia part) of each dnia import in ``node``."""
    out: list[tuple[int, str]] = []
    for n in ast.walk(node):
        names: list[str] = []
        if isinstance(n, ast.ImportFrom) and n.module and n.level == 0:
            if n.module == "dnia":
                names = [a.name for a in n.names]
            elif n.module.startswith("dnia."):
                names = [n.module.split(".")[1]]
        elif isinstance(n, ast.Import):
            names = [a.name.split(".")[1] for a in n.names if a.name.startswith("dnia.")]
        out += [(n.lineno, name) for name in names if name != "__version__"]
    return out


def test_every_part_of_the_package_has_a_layer() -> None:
    parts = {_part(p) for p in _modules()} - {"dnia"}
    assert parts - set(LAYER_OF) == set(), "add the new module to LAYERS and the architecture page"
    assert set(LAYER_OF) - parts == set(), "LAYERS names a module the package no longer has"


def test_layers_import_downwards_only() -> None:
    wrong = []
    for path in _modules():
        part = _part(path)
        if part == "dnia":  # the package root loads dnia.loader lazily for load_dataset
            continue
        for line, imported in _imported_parts(ast.parse(path.read_text())):
            if imported in LAYER_OF and LAYER_OF[imported] > LAYER_OF[part]:
                wrong.append(f"{path.relative_to(PACKAGE.parent)}:{line} imports dnia.{imported}")
    assert wrong == [], "a lower layer imports a higher one:\n" + "\n".join(wrong)


def _eval_part(path: Path) -> str | None:
    """The module or subpackage of ``dnia.eval`` that ``path`` belongs to (None outside eval)."""
    rel = path.relative_to(PACKAGE)
    if rel.parts[0] != "eval" or rel.parts[1] == "__init__.py":
        return None
    return rel.parts[1].removesuffix(".py")


def _eval_imports(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, part of dnia.eval) of each import of ``dnia.eval.<part>`` in ``tree``."""
    out: list[tuple[int, str]] = []
    for n in ast.walk(tree):
        if isinstance(n, ast.ImportFrom) and n.module and n.level == 0:
            if n.module.startswith("dnia.eval."):
                out.append((n.lineno, n.module.split(".")[2]))
            elif n.module == "dnia.eval":
                out += [(n.lineno, a.name) for a in n.names]
        elif isinstance(n, ast.Import):
            out += [
                (n.lineno, a.name.split(".")[2])
                for a in n.names
                if a.name.count(".") >= 2 and a.name.startswith("dnia.eval.")
            ]
    return out


def test_every_part_of_eval_has_a_layer() -> None:
    parts = {_eval_part(p) for p in _modules()} - {None}
    assert parts - set(EVAL_LAYER_OF) == set(), "add the new part of eval/ to EVAL_LAYERS"
    assert set(EVAL_LAYER_OF) - parts == set(), "EVAL_LAYERS names a part eval/ no longer has"


def test_eval_parts_import_downwards_only() -> None:
    wrong = []
    for path in _modules():
        part = _eval_part(path)
        if part is None:
            continue
        for line, imported in _eval_imports(ast.parse(path.read_text())):
            if EVAL_LAYER_OF.get(imported, -1) > EVAL_LAYER_OF[part]:
                wrong.append(
                    f"{path.relative_to(PACKAGE.parent)}:{line} imports dnia.eval.{imported}"
                )
    assert wrong == [], "a lower part of eval/ imports a higher one:\n" + "\n".join(wrong)


def _module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _top_level_imports(tree: ast.Module, known: set[str]) -> set[str]:
    """The dnia modules a module imports when it is loaded (not inside functions)."""
    out: set[str] = set()
    for n in tree.body:
        if isinstance(n, ast.If):  # ``if TYPE_CHECKING:`` imports nothing at run time
            continue
        if (
            isinstance(n, ast.ImportFrom)
            and n.module
            and n.level == 0
            and n.module.startswith("dnia")
        ):
            subs = {f"{n.module}.{a.name}" for a in n.names} & known
            out |= subs or ({n.module} & known)
        elif isinstance(n, ast.Import):
            out |= {a.name for a in n.names} & known
    return out


def test_no_module_imports_itself_through_others() -> None:
    """No import cycle among dnia's modules at load time: a cycle makes the import order matter."""
    paths = {_module_name(p): p for p in _modules()}
    graph = {
        m: _top_level_imports(ast.parse(p.read_text()), set(paths)) - {m} for m, p in paths.items()
    }
    state: dict[str, int] = {}
    cycles: list[str] = []

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycles.append(" -> ".join([*stack[stack.index(d) :], d]))
            elif d not in state:
                visit(d, [*stack, d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert cycles == [], "import cycles:\n" + "\n".join(cycles)


def test_no_two_parts_of_the_package_import_each_other() -> None:
    """Parts of one layer may import each other, but never both ways (deferred imports too):
    a two-way dependency means a name lives in the wrong part."""
    uses: dict[str, dict[str, str]] = {}
    for path in _modules():
        part = _part(path)
        for line, imported in _imported_parts(ast.parse(path.read_text())):
            if imported != part and part != "dnia":
                uses.setdefault(part, {}).setdefault(
                    imported, f"{path.relative_to(PACKAGE.parent)}:{line}"
                )
    both = [
        f"{a} <-> {b} ({uses[a][b]}, {uses[b][a]})"
        for a in sorted(uses)
        for b in sorted(uses[a])
        if a < b and a in uses.get(b, {})
    ]
    assert both == [], "parts that import each other:\n" + "\n".join(both)


def test_no_function_is_over_100_lines() -> None:
    long = []
    for path in _modules():
        for n in ast.walk(ast.parse(path.read_text())):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = n.end_lineno - n.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(PACKAGE.parent)}:{n.lineno} {n.name} ({lines})")
    assert long == [], "split these at their natural seams:\n" + "\n".join(long)


def test_a_module_over_500_lines_says_why_at_its_top() -> None:
    silent = []
    for path in _modules():
        text = path.read_text()
        if text.count("\n") > MAX_MODULE_LINES and LONG_MODULE_REASON not in text[:4000]:
            silent.append(str(path.relative_to(PACKAGE.parent)))
    assert silent == [], f"say at the top why the module is {LONG_MODULE_REASON} ...: {silent}"


def test_an_import_inside_a_function_says_why_it_is_deferred() -> None:
    silent = []
    for path in _modules():
        lines = path.read_text().splitlines()
        for n in ast.walk(ast.parse("\n".join(lines))):
            if not isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for imp in ast.walk(n):
                if not isinstance(imp, (ast.Import, ast.ImportFrom)):
                    continue
                here = lines[imp.lineno - 1 : imp.end_lineno]
                above = lines[imp.lineno - 2] if imp.lineno >= 2 else ""
                if not any(DEFERRED_REASON.search(t) for t in [above, *here]):
                    silent.append(f"{path.relative_to(PACKAGE.parent)}:{imp.lineno}")
    assert silent == [], (
        "an import inside a function defers a heavy dependency or breaks a cycle, and says "
        "so ('# deferred: torch', '# cycle: ...'); otherwise it goes to the top:\n"
        + "\n".join(sorted(set(silent)))
    )
