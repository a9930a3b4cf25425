"""Append-only JSONL logs: crash-safe appends under a lock, a torn last line dropped, identity keys.

The generic half of dnia's caches: the results of ``dnia eval``
(:mod:`dnia.eval.results`) and the generation cache of the reasoning stage
and the attack (:mod:`dnia.eval.gencache`) are both an :class:`AppendLog`
keyed by an identity (:func:`identity_key`: the sha256 of an identity's
canonical JSON).  Each append is one JSON line per row, flushed and fsynced
before it returns; a torn last line (a kill mid-write) is cut off when the
file is next opened; ``<file>.lock`` keeps two writers apart.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
from collections.abc import Callable, Hashable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from dnia.errors import DniaError
from dnia.lock import LockBusy, flocked


def identity_key(identity: Mapping[str, Any]) -> str:
    """The sha256 of an identity's canonical JSON (sorted keys): the cache's scorer key."""
    text = json.dumps(identity, sort_keys=True, ensure_ascii=False, separators=(",", ":"))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def identity_slug(identity: Mapping[str, Any]) -> str:
    """A file-safe name for a scorer: ``<backend>-<model>-<key[:10]>``."""
    backend = str(identity.get("backend", "scorer"))
    model = str(identity.get("model", identity.get("name", "")))
    model = model.rstrip("/").split("/")[-1] if "/" in model else model
    base = re.sub(r"[^A-Za-z0-9._-]+", "-", f"{backend}-{model}").strip("-.") or "scorer"
    return f"{base[:60]}-{identity_key(identity)[:10]}"


def canonical_json(value: Any) -> str:
    """``value`` as compact JSON with sorted keys (what the cache hashes)."""
    return json.dumps(
        value, sort_keys=True, ensure_ascii=False, separators=(",", ":"), allow_nan=False
    )


def parse_lines(path: Path, data: bytes, required: Sequence[str]) -> tuple[list[dict], int]:
    """Rows of ``data`` and the byte length of its complete, valid part."""
    rows: list[dict] = []
    good = 0
    pos = 0
    line_no = 0
    while pos < len(data):
        nl = data.find(b"\n", pos)
        end = len(data) if nl < 0 else nl + 1
        chunk = data[pos:end]
        line_no += 1
        last = end >= len(data)
        text = chunk.strip()
        if not text:
            pos = end
            good = end
            continue
        try:
            row = json.loads(text)
            if not isinstance(row, dict):
                raise ValueError("not an object")
            missing = [f for f in required if f not in row]
            if missing:
                raise ValueError(f"missing {', '.join(missing)}")
        except (ValueError, UnicodeDecodeError) as exc:
            if last:  # a torn last line: a run was killed while writing it
                break
            raise DniaError(
                f"{path} line {line_no}: not a valid row ({exc}); the file is damaged, "
                "move it away to re-run"
            ) from None
        if nl < 0:  # a complete object without its newline: keep it, but mark the tail
            rows.append(row)
            good = end
            break
        rows.append(row)
        pos = end
        good = end
    return rows, good


def read_log(path: str | Path, required: Sequence[str]) -> list[dict]:
    """Every row of a JSONL log file (rows with the ``required`` fields), in file order; a torn last line is dropped.

    Raises
    ------
    DniaError
        For an unreadable file or a malformed line before the last one.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    except OSError as exc:
        raise DniaError(f"{path}: cannot read ({exc.strerror or exc})") from None
    rows, _ = parse_lines(path, data, required)
    return rows


class AppendLog:
    """A JSONL file opened for appending: its rows, a lock, and crash-safe appends.

    Use as a context manager; ``rows`` and ``keys`` hold what the file had
    when it was opened plus what was appended since.  ``required`` are the
    fields every row must have; ``key`` makes a row's identity (an append of
    a row whose key is present is skipped).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        required: Sequence[str],
        key: Callable[[Mapping[str, Any]], Hashable],
        what: str = "dnia eval",
    ) -> None:
        self.path = Path(path)
        self.required = tuple(required)
        self.key = key
        self.what = what
        self.rows: list[dict] = []
        self.keys: set[Hashable] = set()
        self._lock_stack: contextlib.ExitStack | None = None  # holds the flock of path.lock
        self._fh = None

    def __enter__(self) -> AppendLog:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock()
        try:
            self._open()
        except BaseException:
            self._unlock()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _lock(self) -> None:
        lock_path = self.path.with_name(self.path.name + ".lock")
        stack = contextlib.ExitStack()
        try:
            stack.enter_context(flocked(lock_path, blocking=False))
        except LockBusy:
            raise DniaError(
                f"{self.path}: another {self.what} is writing this file; wait for it "
                "or use another output folder"
            ) from None
        self._lock_stack = stack

    def _unlock(self) -> None:
        if self._lock_stack is not None:
            with contextlib.suppress(OSError):
                self._lock_stack.close()
            self._lock_stack = None

    def _open(self) -> None:
        data = self.path.read_bytes() if self.path.exists() else b""
        rows, good = parse_lines(self.path, data, self.required)
        self._fh = open(self.path, "ab")  # noqa: SIM115 - held for the run
        if good < len(data) or (data and not data.endswith(b"\n")):
            # Cut the torn tail off (or end a complete last line) before appending.
            self._fh.truncate(good)
            if good and not data[:good].endswith(b"\n"):
                self._fh.write(b"\n")
            self._fh.flush()
            os.fsync(self._fh.fileno())
        self.rows = rows
        self.keys = {self.key(r) for r in rows}

    def append(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Append rows (one JSON line each), flush and fsync; rows already present are skipped."""
        if self._fh is None:
            raise RuntimeError(f"{self.path}: the log is not open")
        lines, new, keys = [], [], set()
        for row in rows:
            key = self.key(row)
            if key in self.keys or key in keys:
                continue
            # Serialise first: a row that cannot be written (NaN) changes nothing.
            lines.append(json.dumps(row, ensure_ascii=False, allow_nan=False) + "\n")
            keys.add(key)
            new.append(dict(row))
        if not lines:
            return
        self._fh.write("".join(lines).encode("utf-8"))
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.keys |= keys
        self.rows.extend(new)

    def close(self) -> None:
        """Close the file and release the lock."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        self._unlock()


def iter_batches(items: Sequence[Any], size: int) -> Iterator[Sequence[Any]]:
    """``items`` in consecutive slices of ``size``."""
    if size < 1:
        raise ValueError(f"batch size must be positive, got {size}")
    for start in range(0, len(items), size):
        yield items[start : start + size]
