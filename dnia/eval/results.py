"""Per-item evaluation results in JSONL: the record of a run and its resumable cache.

One file per scorer under the output folder, ``DIR/results/<scorer>.jsonl``
(``<scorer>`` is the model name made file-safe plus the first 10 hex digits
of :func:`identity_key`), one JSON object per line and per (clip, mode,
inputs):

``clip_id``, ``mode``, ``prompt_sha256``
    The item, and the sha256 of the exact prompt text scored.
``logprobs``
    The five natural-log probabilities of " A".." E" the scorer returned.
``rho``, ``pick``, ``choice``
    Their normalised distribution, its argmax (0 = A) and that letter.
``label``, ``answer``, ``uncertainty``, ``label_distribution``, ``label_source``
    The human label (0-4) and its letter, LU/VU, and rho* with how it was
    made (:mod:`dnia.labels`).
``kl``
    KL(rho || rho*) in nats (the confidence is its inverse: :mod:`dnia.eval.metrics`).
``scorer``, ``scorer_key``, ``spec``
    The scorer's identity (backend, model, revision, dtype, ...: never an API
    key), its hash, and the spec it was loaded from.
``reasoning``, ``reasoning_source``, ``generator``
    For modes with reasoning (or the LLM attack): the reasoning text in the
    prompt, how it was extracted from the generator's answer
    (:data:`dnia.eval.reasoning.SOURCES`), and the generator's identity.
``attack_transcription``, ``attack_fallback``
    For attack modes: the paraphrase that replaced the transcription and
    option A, and ``"rule"`` where the LLM paraphraser's answer was unusable.
``audio_sha256``
    For audio modes: the sha256 of the clip's audio file the scorer heard.
``reused_from``
    Present when the log-probabilities were not scored again but copied
    from a row with the same scorer and the same prompt hash: of another mode
    (a threshold study cell whose cue block equals the cues table's, say), or
    of the same item scored against an older label or rho*; that row's mode.

**The cache.**  An item is done when the file has a row with the same
scorer key, mode and clip and the same inputs: the prompt hash and every
field of :data:`INPUT_FIELDS` (the label and rho* it is scored against, the
reasoning and its generator, the attack paraphrase, the audio of an audio
mode: :data:`AUDIO_INPUT_FIELDS`, hashed only where present, so text rows
hash as they did before audio modes existed), hashed together by
:func:`item_sha256`; the scorer's options are in its key.  A re-run scores
only the others, so a finished run re-run calls no scorer and a killed run
resumes where it stopped; a row whose inputs changed (a label corrected, a
votes CSV that moves rho*) is stale: it is never served, the item is scored
again (from the same scorer's log-probabilities for the same prompt where the
file has them, since those depend on the prompt alone).  Rows of older
versions carry the same fields, so their hash is computed the same way.
Rows are appended in batches, each batch flushed and fsynced before the next
is scored, so a kill loses at most the batch in flight.  A kill in the middle
of a write leaves a torn last line: :func:`read_rows` drops it and
:meth:`ResultsFile.append` cuts it off before appending, so no item is lost
or duplicated.  A malformed line that is *not* the last is corruption, and
reading stops with an error naming the file and the line.

A (scorer, mode, clip) may have several rows (its label or prompt changed);
which of them the report uses is the run record's business
(:mod:`dnia.eval.current`), never the file order.  An exclusive lock on
``<file>.lock`` keeps two runs from appending to one file at once.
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

RESULTS_DIR = "results"

#: The fields every result row has (others are optional).
REQUIRED_FIELDS: tuple[str, ...] = (
    "clip_id",
    "mode",
    "prompt_sha256",
    "logprobs",
    "rho",
    "pick",
    "label",
    "uncertainty",
    "scorer",
    "scorer_key",
)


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


#: The fields of a row that are inputs of its result (besides the scorer, mode, clip and prompt).
INPUT_FIELDS: tuple[str, ...] = (
    "label",
    "answer",
    "uncertainty",
    "label_distribution",
    "label_source",
    "reasoning",
    "reasoning_source",
    "generator",
    "attack_transcription",
    "attack_fallback",
)

#: Inputs hashed only where a row has them (added after rows were written without them).
AUDIO_INPUT_FIELDS: tuple[str, ...] = ("audio_sha256",)


def canonical_json(value: Any) -> str:
    """``value`` as compact JSON with sorted keys (what the cache hashes)."""
    return json.dumps(
        value, sort_keys=True, ensure_ascii=False, separators=(",", ":"), allow_nan=False
    )


def item_sha256(row: Mapping[str, Any]) -> str:
    """The sha256 of a row's inputs: its prompt hash and its :data:`INPUT_FIELDS`.

    An absent field counts as ``null``, so rows of older versions (and rows
    of modes without reasoning or attack) hash like the rows written now.
    """
    inputs = {f: row.get(f) for f in INPUT_FIELDS}
    inputs.update({f: row[f] for f in AUDIO_INPUT_FIELDS if row.get(f)})
    inputs["prompt_sha256"] = row["prompt_sha256"]
    return hashlib.sha256(canonical_json(inputs).encode("utf-8")).hexdigest()


def row_key(row: Mapping[str, Any]) -> tuple[str, str, str, str]:
    """``(scorer_key, mode, clip_id, item_sha256)``: what makes a result unique."""
    return (row["scorer_key"], row["mode"], row["clip_id"], item_sha256(row))


def _parse_lines(
    path: Path, data: bytes, required: Sequence[str] = REQUIRED_FIELDS
) -> tuple[list[dict], int]:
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


def read_rows(path: str | Path, required: Sequence[str] = REQUIRED_FIELDS) -> list[dict]:
    """Every row of a results (or other JSONL log) file, in file order; a torn last line is dropped.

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
    rows, _ = _parse_lines(path, data, required)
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
        required: Sequence[str] = REQUIRED_FIELDS,
        key: Callable[[Mapping[str, Any]], Hashable] = row_key,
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
        rows, good = _parse_lines(self.path, data, self.required)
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
            raise RuntimeError("ResultsFile is not open")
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


class ResultsFile(AppendLog):
    """The results file of one scorer (rows of :data:`REQUIRED_FIELDS`, keyed by :func:`row_key`)."""

    def __init__(self, path: str | Path) -> None:
        super().__init__(path, required=REQUIRED_FIELDS, key=row_key, what="dnia eval")


def results_path(out_dir: str | Path, identity: Mapping[str, Any]) -> Path:
    """Where the results of the scorer with ``identity`` go under ``out_dir``."""
    return Path(out_dir) / RESULTS_DIR / f"{identity_slug(identity)}.jsonl"


def results_files(out_dir: str | Path) -> list[Path]:
    """The results files of an output folder, sorted by name."""
    folder = Path(out_dir) / RESULTS_DIR
    return sorted(folder.glob("*.jsonl")) if folder.is_dir() else []


def read_results(out_dir: str | Path) -> list[dict]:
    """Every row of every results file of ``out_dir`` (see :func:`read_rows`)."""
    rows: list[dict] = []
    for path in results_files(out_dir):
        rows.extend(read_rows(path))
    return rows


def iter_batches(items: Sequence[Any], size: int) -> Iterator[Sequence[Any]]:
    """``items`` in consecutive slices of ``size``."""
    if size < 1:
        raise ValueError(f"batch size must be positive, got {size}")
    for start in range(0, len(items), size):
        yield items[start : start + size]
