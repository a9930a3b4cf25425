"""What every command checks before it starts, from one table: outputs, inputs and numbers.

:data:`COMMAND_PATHS` says, for every command, which of its parameters name
a DNIA root, which name something it writes (an output: ``--out``,
``--json``, ``-o``, ``--to``, ``--cache-dir``, the vote database ``--db``)
and which name a file it reads (``--manifest``, ``--votes``,
``--annotation``, ``--instructions``, ``decide AUDIO``).  Every command runs
:func:`check_command` through :func:`dnia.cli.common.handle_errors` before its
body, so before any model loads or worker starts:

* each output is checked by :func:`dnia.outputs.check_output` against the
  command's roots (their annotation, audio, originals, derived tables,
  votes, manifest, lock and history) and the files it reads, except where
  it lies inside the command's documented destination (``allowed``);
  a ``--db`` URL is first checked as a URL (:func:`dnia.annotate.db_url.check_db_url`)
  and the SQLite file it names is checked as any other output;
* each input that exists must be a regular file or a folder (a FIFO would
  hang the command, a device would be read forever), and a text input must
  be UTF-8;
* every number given to a float option must be finite (``nan`` and ``inf``
  pass click's ranges, and a study whose time limit is ``nan`` never unlocks).

A refusal is one line and exit 2, and nothing has been written.  The test
``tests/safety/test_every_output_option.py`` walks the click tree and fails
for a path option missing from this table, so no command can skip the rule.
"""

from __future__ import annotations

import math
import os
import stat
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click

from dnia.annotate.db_url import check_db_url, sqlite_file
from dnia.errors import DniaError
from dnia.outputs import check_output

#: The part of a text input read to check that it is UTF-8, in bytes (a larger file is
#: checked up to here; its reader reports anything later with the row).
TEXT_CHECK_BYTES = 64 << 20


class DatabaseUrl(click.ParamType):
    """The type of a ``--db`` option: an SQLAlchemy URL, checked by :func:`check_command`.

    A type of its own so that the vote database is found among a command's
    outputs by its type, as paths are by ``click.Path``.
    """

    name = "URL"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> str:
        return str(value)


class InputRefused(DniaError):
    """An input path that is not a regular file or folder, or text that is not UTF-8 (exit 2)."""


@dataclass(frozen=True)
class Output:
    """A parameter naming something the command writes.

    Attributes
    ----------
    param:
        The click parameter's name (``json_path`` for ``--json``).
    allowed:
        The command's documented destinations, relative to its first root
        (``derived``, ``votes/votes.csv``): an output inside one is accepted.
    is_root:
        The output is itself a root the command lays out (``ingest --to``,
        ``normalise --out``): its own annotation does not make it a root to guard.
    url:
        The value is an SQLAlchemy URL (``--db``); the SQLite file it names is checked.
    """

    param: str
    allowed: tuple[str, ...] = ()
    is_root: bool = False
    url: bool = False


@dataclass(frozen=True)
class Paths:
    """The path parameters of one command.

    Attributes
    ----------
    roots:
        Parameters naming DNIA roots the command reads or writes (guarded by
        every output but the parameter itself).
    outputs:
        What the command writes.
    reads:
        Parameters naming files or folders the command reads: protected from
        its outputs, and refused when they are FIFOs, devices or sockets.
        ``"out_dir/results"`` names the folder ``results`` inside ``out_dir``.
    text:
        Of ``reads``, those that are text files: they must be UTF-8.
    """

    roots: tuple[str, ...] = ("root",)
    outputs: tuple[Output, ...] = ()
    reads: tuple[str, ...] = ()
    text: tuple[str, ...] = ()


#: The vote database of ``dnia annotate``: any SQLite file under ``ROOT/votes/``.
_DB = Output("db", allowed=("votes",), url=True)

#: Every command's path parameters, by command path (``"annotate export"``).
COMMAND_PATHS: dict[str, Paths] = {
    "validate": Paths(
        outputs=(Output("json_path"),), reads=("manifest_path",), text=("manifest_path",)
    ),
    "manifest": Paths(outputs=(Output("out", allowed=("data_manifest.csv",)),)),
    "normalise": Paths(
        roots=("root", "out"), outputs=(Output("out", is_root=True), Output("json_path"))
    ),
    "split": Paths(),
    "precompute-cues": Paths(),
    "transcribe": Paths(outputs=(Output("json_path"),)),
    "options": Paths(outputs=(Output("cache_dir"), Output("json_path"))),
    "plot": Paths(outputs=(Output("output"),)),
    "export": Paths(outputs=(Output("out"),), reads=("votes_path",), text=("votes_path",)),
    "download": Paths(roots=(), outputs=(Output("to", is_root=True),)),
    "ingest": Paths(
        roots=(),
        outputs=(Output("to", is_root=True),),
        reads=("source", "annotation"),
        text=("annotation",),
    ),
    "eval run": Paths(
        outputs=(Output("out"), Output("cache_dir")), reads=("votes",), text=("votes",)
    ),
    "eval grid": Paths(
        outputs=(Output("out"), Output("cache_dir")), reads=("votes",), text=("votes",)
    ),
    "eval report": Paths(roots=("root",), outputs=(Output("dest"),), reads=("out_dir/results",)),
    "annotate invite": Paths(outputs=(_DB,)),
    "annotate annotators": Paths(outputs=(_DB,)),
    "annotate serve": Paths(outputs=(_DB,), reads=("instructions",), text=("instructions",)),
    "annotate export": Paths(outputs=(Output("out", allowed=("votes/votes.csv",)), _DB)),
    "annotate stats": Paths(outputs=(Output("json_path"), _DB)),
    "decide": Paths(roots=(), reads=("audio",)),
    "demo": Paths(roots=(), outputs=(Output("out"),)),
}


def command_path(ctx: click.Context) -> str:
    """The command's name below ``dnia`` (``"annotate export"``, ``"eval run"``)."""
    names: list[str] = []
    while ctx.parent is not None:
        names.append(ctx.info_name or "")
        ctx = ctx.parent
    return " ".join(reversed(names))


def _option(ctx: click.Context, param: str) -> str:
    """How the user names ``param`` (``--json``), for the messages."""
    for p in ctx.command.params:
        if p.name == param:
            opts = [o for o in p.opts if o.startswith("--")] or p.opts
            return opts[0] if isinstance(p, click.Option) else param.upper()
    return param


def _read_paths(spec: str, params: Mapping[str, Any]) -> str | None:
    """The path a ``reads`` entry names (``out_dir/results``: inside ``out_dir``), or None."""
    name, _, sub = spec.partition("/")
    value = params.get(name)
    if value is None:
        return None
    return str(Path(value) / sub) if sub else str(value)


def _kind(mode: int) -> str | None:
    """What a file that is neither regular nor a folder is, for the message; None if it is fine."""
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    for test, what in (
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return what
    return "not a regular file"


def check_input(path: str, *, option: str, text: bool = False) -> None:
    """Refuse an input that would hang or mislead the command (module docstring).

    A path that does not exist is left to the command, which says what it expected.
    """
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return
    what = _kind(mode)
    if what is not None:
        raise InputRefused(f"{option} {path}: is {what}; expected a regular file")
    if text and stat.S_ISREG(mode):
        _check_utf8(path, option=option)


def _check_utf8(path: str, *, option: str) -> None:
    """Refuse a text input whose first :data:`TEXT_CHECK_BYTES` bytes are not UTF-8."""
    try:
        with open(path, "rb") as fh:
            data = fh.read(TEXT_CHECK_BYTES)
    except OSError:
        return  # the command reports what it cannot read, naming the file
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.reason == "unexpected end of data" and len(data) == TEXT_CHECK_BYTES:
            return  # a character cut by the check's own limit
        line = data.count(b"\n", 0, exc.start) + 1
        raise InputRefused(
            f"{option} {path}: not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line}); "
            "save it as UTF-8"
        ) from None


def _numbers(value: Any) -> Iterator[float]:
    """The floats in a parameter's value (one, or several for ``multiple``/``nargs``)."""
    if isinstance(value, float):
        yield value
    elif isinstance(value, (tuple, list)):
        for v in value:
            yield from _numbers(v)


def check_numbers(ctx: click.Context) -> None:
    """Refuse ``nan`` and infinities given to any float option of the command."""
    for p in ctx.command.params:
        if not isinstance(p.type, click.types.FloatParamType):
            continue
        for x in _numbers(ctx.params.get(p.name)):
            if not math.isfinite(x):
                raise DniaError(f"{_option(ctx, p.name or '')} {x}: expected a finite number")


def _output_path(ctx: click.Context, out: Output, value: str) -> str:
    """The file an output names: the value, or the SQLite file of a ``--db`` URL."""
    if not out.url:
        return value
    url = check_db_url(value, option=_option(ctx, out.param))
    found = sqlite_file(url)
    return "" if found is None else str(found)


#: How deep below a root-to-be :func:`check_new_root` looks for a root it would hold.
HELD_ROOT_DEPTH = 2


def check_new_root(path: str, *, option: str) -> None:
    """Refuse to lay out a root in a folder that holds another root (up to two levels down).

    Its ``annotation.csv`` and ``audio/`` would sit above the other root's, and
    every command on either would then guard, lock and scan both.
    """
    top = Path(path).expanduser()
    level = [top]
    for _ in range(HELD_ROOT_DEPTH):
        below = []
        for folder in level:
            try:
                children = [c for c in folder.iterdir() if c.is_dir() and not c.is_symlink()]
            except OSError:
                continue
            for child in children:
                if (child / "annotation.csv").is_file():
                    raise DniaError(
                        f"{option} {path}: holds the DNIA root {child}; lay the new root out "
                        "in a folder of its own"
                    )
            below += children
        level = below


def check_paths(ctx: click.Context, spec: Paths) -> None:
    """Check the command's inputs, then its outputs (module docstring)."""
    params = ctx.params
    reads = [_read_paths(r, params) for r in spec.reads]
    for r, path in zip(spec.reads, reads):
        if path is not None and "/" not in r:
            check_input(path, option=_option(ctx, r), text=r in spec.text)
    for out in spec.outputs:
        value = params.get(out.param)
        if value is None:
            continue
        path = _output_path(ctx, out, str(value))
        if not path:
            continue  # a PostgreSQL URL: no file of ours to guard
        roots = [str(params[r]) for r in spec.roots if r != out.param and params.get(r)]
        allowed = [Path(roots[0]) / a for a in out.allowed] if roots else []
        if out.is_root:
            check_new_root(path, option=_option(ctx, out.param))
        check_output(
            path,
            option=_option(ctx, out.param),
            roots=roots,
            reads=[p for p in reads if p is not None],
            allowed=allowed,
            output_is_root=out.is_root,
        )


def check_command(ctx: click.Context | None) -> None:
    """Run every check of :data:`COMMAND_PATHS` for the command of ``ctx`` (none outside click)."""
    if ctx is None:
        return
    check_numbers(ctx)
    spec = COMMAND_PATHS.get(command_path(ctx))
    if spec is not None:
        check_paths(ctx, spec)
