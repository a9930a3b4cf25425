"""The loader's Arrow cache: keys that change with every input, remembered audio facts, atomic entries.

The cache key covers everything a table is built from (the annotation's
bytes, the size, modification and change times and inode of every audio
file, the derived tables', the votes (the explicit CSV's or the root's
``votes/``, and the rho rule), the toolkit's code), so a
changed file is rebuilt, never served stale.  Audio is measured (sha256,
duration, level) once per file and remembered by the same file facts.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import os
import shutil
import sys
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa

from dnia import __version__
from dnia.annotate.evidence import read_evidence
from dnia.errors import DniaError
from dnia.fsutil import atomic_write_text, sha256_file
from dnia.parallel import map_ordered
from dnia.root import Root

if TYPE_CHECKING:
    from dnia.loader.build import BuiltConfig

#: Bumped when the layout of the cache changes.
_CACHE_FORMAT = 1


def _stat_key(path: Path) -> list[int] | None:
    """What changes when a file changes: size, mtime, ctime (ns) and inode; None if absent."""
    try:
        st = path.stat()
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]


def _audio_stats(audio_dir: Path) -> dict[str, list[int]]:
    """Stat keys of every file in ``audio_dir`` by name (empty when it is absent)."""
    out: dict[str, list[int]] = {}
    try:
        entries = list(os.scandir(audio_dir))
    except OSError:
        return out
    for e in entries:
        try:
            if not e.is_file():
                continue
            st = e.stat()
        except OSError:
            continue
        out[e.name] = [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]
    return out


def _file_sha256(path: Path) -> str:
    try:
        return sha256_file(path)
    except OSError as exc:
        raise DniaError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _code_stamp(modules: Iterable[str]) -> list[Any]:
    """Stat keys of the source files of ``modules``, so a code change invalidates the cache."""
    stamp: list[Any] = [__version__, _CACHE_FORMAT]
    for name in modules:
        mod = sys.modules.get(name)
        if mod is None:
            try:
                mod = importlib.import_module(name)
            except ImportError:
                stamp.append([name, None])
                continue
        f = getattr(mod, "__file__", None)
        stamp.append([name, _stat_key(Path(f)) if f else None])
    return stamp


#: Derived tables each config reads (besides the annotation and the audio).
_DERIVED_OF: dict[str, tuple[str, ...]] = {
    "clips": ("cues", "splits"),
    "words": ("words", "splits"),
    "segments": ("segments", "splits"),
    "frames": ("frames", "splits"),
    "cues": ("cues", "splits"),
    "prompts": ("cues", "splits"),
}

_CODE_OF: dict[str, tuple[str, ...]] = {
    "clips": (
        "dnia.loader",
        "dnia.loader.build",
        "dnia.loader.cache",
        "dnia.loader.configs",
        "dnia.clips_table",
        "dnia.labels",
        "dnia.annotate.evidence",
        "dnia.sources",
        "dnia.schema",
        "dnia.audio.facts",
    ),
}

#: The configs whose rows carry the label distributions.
_VOTED = ("clips", "prompts")


@dataclass(frozen=True)
class _Request:
    root: Path
    name: str
    embed_audio: bool = False
    votes_path: Path | None = None
    prompt_modes: tuple[str, ...] | None = None
    rho: str = "votes"
    keep_unheard: bool = False

    def fingerprint(self) -> str:
        r = Root(self.root)
        code = list(_CODE_OF["clips"])
        if self.name == "prompts":
            code.append("dnia.prompting.prompts")
        key = {
            "code": _code_stamp(code),
            "config": self.name,
            "embed_audio": self.embed_audio,
            "prompt_modes": list(self.prompt_modes) if self.prompt_modes else None,
            "root": str(self.root),
            "annotation": _file_sha256(r.annotation_path),
            "audio": sorted(_audio_stats(r.audio_dir).items()),
            "votes": _votes_key(self.root, self.votes_path) if self.name in _VOTED else None,
            "rho": self.rho,
            "keep_unheard": self.keep_unheard,
            "derived": {d: _stat_key(r.derived(d)) for d in _DERIVED_OF[self.name]},
        }
        blob = json.dumps(key, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()


def _votes_key(root: Path, votes_path: Path | None) -> list[str] | None:
    """What the label distributions are made from: the votes file and a hash of its votes."""
    evidence = read_evidence(root, votes_path)
    return [str(evidence.origin), evidence.fingerprint()] if evidence else None


def _root_cache(base: Path, root: Path) -> Path:
    tag = hashlib.sha256(str(root).encode()).hexdigest()[:16]
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in root.name)[:40] or "root"
    return base / f"{safe}-{tag}"


def _facts_to_json(f: Any) -> dict[str, Any]:
    d = f.to_dict()
    d["problems"] = [list(p) for p in d.get("problems") or []]
    return d


def _facts_from_json(d: Mapping[str, Any]) -> Any:
    from dnia.audio.facts import AudioFacts  # deferred: soundfile

    d = dict(d)
    d["problems"] = [tuple(p) for p in d.get("problems") or []]
    return AudioFacts(**d)


def measure_cached(
    root: Path, records: Sequence[Any], *, jobs: int | None = 1, cache: Path | None = None
) -> dict[str, Any]:
    """Audio facts of every record (``None`` where absent), measuring only new or changed files.

    Facts are remembered in ``cache/audio_facts.json`` keyed by the file's
    size, modification and change times and inode.
    """

    r = Root(root)
    stats = _audio_stats(r.audio_dir)
    memo: dict[str, Any] = {}
    memo_path = cache / "audio_facts.json" if cache else None
    if memo_path and memo_path.is_file():
        with contextlib.suppress(OSError, ValueError):
            memo = json.loads(memo_path.read_text(encoding="utf-8"))
    out: dict[str, Any] = {}
    todo = []
    for rec in records:
        st = stats.get(rec.audio_name)
        path = r.audio_path(rec)
        if st is None or not path.is_file():
            out[rec.clip_id] = None
            continue
        hit = memo.get(rec.audio_name)
        if hit and hit.get("stat") == st:
            try:
                out[rec.clip_id] = _facts_from_json(hit["facts"])
                continue
            except (TypeError, KeyError):
                pass
        todo.append((rec, path, st))
    if todo:
        from dnia.audio.facts import measure  # deferred: soundfile

        measured = map_ordered(measure, [p for _, p, _ in todo], jobs=jobs, desc="measuring")
        for (rec, _, st), facts in zip(todo, measured):
            out[rec.clip_id] = facts
            facts.path = str(r.audio_path(rec))
            memo[rec.audio_name] = {"stat": st, "facts": _facts_to_json(facts)}
        if memo_path:
            keep = {k: v for k, v in memo.items() if k in stats}
            with contextlib.suppress(OSError):
                atomic_write_text(memo_path, json.dumps(keep, sort_keys=True))
    return out


def _write_entry(base: Path, fingerprint: str, built: BuiltConfig) -> Path:
    """Write ``built`` into the cache atomically (a temporary folder renamed into place)."""
    entry = base / f"{built.name}-{fingerprint[:24]}"
    if (entry / "dataset.json").is_file():
        return entry
    base.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{built.name}-", dir=base))
    try:
        files = []
        for i, (split, table) in enumerate(built.splits.items()):
            fname = f"{i:02d}-{_safe(split)}.arrow"
            with (
                pa.OSFile(str(tmp / fname), "wb") as sink,
                pa.ipc.new_stream(sink, table.schema) as writer,
            ):
                writer.write_table(table, max_chunksize=1000)
            files.append([split, fname])
        meta = {
            "config": built.name,
            "fingerprint": fingerprint,
            "splits": files,  # a list: the order of the splits is kept
            "messages": built.messages,
            "audio_sha256": built.audio_sha256,
        }
        (tmp / "dataset.json").write_text(json.dumps(meta, sort_keys=True), encoding="utf-8")
        try:
            os.rename(tmp, entry)
        except OSError:
            if not (entry / "dataset.json").is_file():
                raise
            shutil.rmtree(tmp, ignore_errors=True)  # another process built it first
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for old in base.glob(f"{built.name}-*"):
        if old != entry and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
    return entry


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
