"""``dnia export --format jsonl``: one JSON record per clip for a third-party model.

``OUT/clips.jsonl`` holds, per line, a clip's ``clip_id``, ``audio_name``,
``uncertainty`` (``"LU"``/``"VU"``), ``transcription``, ``choices`` (A..E),
``answer``, ``label`` (0-4), ``label_distribution``, ``label_source``,
``split``, ``duration_s``, ``sample_rate``, ``channels``, ``audio_sha256``,
``cue_text`` (null without a cues table) and the audio as ``--audio`` says:

``path``
    ``audio_path``: the absolute path of the clip's file in the root.
``base64``
    ``audio_base64`` (the file's bytes, standard base64) and ``audio_mime``.
``none``
    no audio field.

A clip without audio has ``audio_path`` / ``audio_base64`` null.  Records are
UTF-8, one per line, keys in the order above.
"""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path
from typing import Any

from dnia.errors import DniaError
from dnia.export.common import (
    ExportResult,
    check_out,
    concat_splits,
    load_built,
    staged_folder,
    uncertainty_names,
)

AUDIO_MODES: tuple[str, ...] = ("path", "base64", "none")

_MIME = {".wav": "audio/wav", ".flac": "audio/flac", ".ogg": "audio/ogg", ".aif": "audio/aiff"}
_MIME[".aiff"] = "audio/aiff"

#: The fields of each record, in order (the audio field follows).
FIELDS: tuple[str, ...] = (
    "clip_id",
    "audio_name",
    "uncertainty",
    "transcription",
    "choices",
    "answer",
    "label",
    "label_distribution",
    "label_source",
    "split",
    "duration_s",
    "sample_rate",
    "channels",
    "audio_sha256",
    "cue_text",
)


def records(root: Path, clips: Any, audio: str) -> list[dict[str, Any]]:
    """The JSON records of a clips table (see the module docstring)."""
    from dnia.root import Root

    r = Root(root)
    cols = clips.to_pydict()
    kinds = uncertainty_names(cols["uncertainty"])
    out = []
    for i in range(clips.num_rows):
        rec: dict[str, Any] = {}
        for f in FIELDS:
            if f == "uncertainty":
                rec[f] = kinds[i]
            else:
                rec[f] = cols[f][i] if f in cols else None
        value = cols["audio"][i]
        path = r.audio_dir / cols["audio_name"][i]
        if audio == "path":
            rec["audio_path"] = str(path.resolve()) if value is not None else None
        elif audio == "base64":
            if value is None:
                rec["audio_base64"] = None
                rec["audio_mime"] = None
            else:
                try:
                    data = path.read_bytes()
                except OSError as exc:
                    raise DniaError(f"{path}: cannot read ({exc.strerror or exc})") from None
                rec["audio_base64"] = base64.b64encode(data).decode("ascii")
                rec["audio_mime"] = _MIME.get(path.suffix.lower(), "application/octet-stream")
        out.append(rec)
    return out


def export_jsonl(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    audio: str = "path",
    force: bool = False,
    votes_path: str | os.PathLike | None = None,
    jobs: int | None = 1,
    **_: Any,
) -> ExportResult:
    """Write ``OUT/clips.jsonl`` for the DNIA root ``root`` (see the module docstring)."""
    from dnia.root import open_root

    if audio not in AUDIO_MODES:
        raise DniaError(f"--audio {audio!r}: expected one of {', '.join(AUDIO_MODES)}")
    rootp = Path(open_root(root).path).resolve()
    outp = check_out(out, rootp, force=force, reads=[votes_path])
    built = load_built(rootp, ["clips"], votes_path=votes_path, jobs=jobs)["clips"]
    clips = concat_splits(built)
    rows = records(rootp, clips, audio)
    result = ExportResult(out=outp, format="jsonl", notes=[t for _, t in built.messages])
    with staged_folder(outp) as tmp, (tmp / "clips.jsonl").open("w", encoding="utf-8") as fh:
        for rec in rows:
            fh.write(json.dumps(rec, ensure_ascii=False) + "\n")
    result.files.append("clips.jsonl")
    result.counts["clips"] = len(rows)
    return result
