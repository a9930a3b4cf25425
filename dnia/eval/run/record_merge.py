"""The run record of a folder with shards: its own record and its shards' records as one.

``dnia eval --shard I/N`` writes ``DIR/results/current.shard-I-of-N.json``
(:mod:`dnia.eval.shards`); :func:`folder_record` reads those beside
``DIR/results/current.json`` and returns one record of the format
:mod:`dnia.eval.run.current` reads, so the report of shards 1/N..N/N equals
the report of one unsharded run of the same clips:

* the shards of one ``N`` are one run: their clips, taken in the order of
  the selection the newest shard recorded (the clips ``--limit`` kept, in
  annotation order), and per scorer and mode the union of the shards' items;
  a shard whose latest run recorded another selection (another ``--limit``,
  a changed annotation) counts as missing;
* the folder's latest run is the newest of the unsharded run and each
  group of shards (by the time in their run ids); per scorer and mode the
  newest entry is used, so a folder may compare a model run in shards with
  one run whole;
* where the latest group lacks a shard, :func:`folder_record` raises, naming
  it, unless ``partial`` (then one note per missing shard says so, and the
  report has the other shards' clips).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dnia.errors import DniaError
from dnia.eval.results import RESULTS_DIR
from dnia.eval.run.current import RECORD_FORMAT, RECORD_NAME, read_record, record_path
from dnia.eval.shards import Shard, deal, shard_of_path


def run_time(run_id: str) -> int:
    """The time (ns since the epoch) a run id of :meth:`RunInfo.new` was made at; 0 if none."""
    try:
        return int(str(run_id).split("-", 1)[0], 16)
    except ValueError:
        return 0


def shard_records(out_dir: str | Path) -> dict[int, dict[int, dict[str, Any]]]:
    """The shards' run records of ``out_dir``: ``N -> I -> record``."""
    folder = Path(out_dir) / RESULTS_DIR
    stem = Path(RECORD_NAME).stem
    found: dict[int, dict[int, dict[str, Any]]] = {}
    paths = sorted(folder.glob(f"{stem}.shard-*-of-*.json")) if folder.is_dir() else []
    for path in paths:
        shard = shard_of_path(path)
        if shard is None or path != record_path(out_dir, shard):
            continue
        data = read_record(out_dir, shard)
        if data is not None:
            found.setdefault(shard.count, {})[shard.index] = data
    return found


def folder_record(
    out_dir: str | Path, *, partial: bool = False
) -> tuple[dict[str, Any] | None, list[str]]:
    """``(the folder's record, notes)``: ``current.json`` and the shards' records as one.

    ``None`` where the folder has no record at all.

    Raises
    ------
    DniaError
        When the latest run is a group of shards with a shard missing and not
        ``partial`` (the message names the shard and the command to run), or a
        record is damaged.
    """
    plain = read_record(out_dir)
    groups = shard_records(out_dir)
    if not groups:
        return plain, []
    candidates: list[tuple[dict[str, Any], list[int]]] = []
    if plain is not None:
        candidates.append((plain, []))
    for count in sorted(groups):
        merged = _merge_group(count, groups[count])
        if merged[0]["latest"] is not None:
            candidates.append(merged)
    if not candidates:
        return plain, []
    newest, missing = max(candidates, key=lambda c: run_time(c[0]["latest"]))
    notes = _missing_notes(out_dir, newest, missing, partial)
    return _combine([c for c, _ in candidates], newest), notes


def _missing_notes(
    out_dir: str | Path, newest: Mapping[str, Any], missing: list[int], partial: bool
) -> list[str]:
    """One line per missing shard of the latest group (raised where not ``partial``)."""
    if not missing:
        return []
    run = newest["runs"][newest["latest"]]
    count = run["shard_count"]
    selection = run.get("selection", [])
    lines = []
    dealt = deal(selection, count)
    for index in missing:
        n = sum(1 for c in selection if dealt[c] == index)
        where = record_path(out_dir, Shard(index, count))
        lines.append(
            f"shard {index}/{count} missing ({where} not there, or of other clips): "
            f"its {n} clips are not in this report"
        )
    if not partial:
        names = ", ".join(f"{i}/{count}" for i in missing)
        raise DniaError(
            f"{Path(out_dir) / RESULTS_DIR}: the latest run is sharded and shard(s) {names} "
            f"have not run (or ran on other clips); run 'dnia eval ... --shard I/{count} "
            f"--out {out_dir}' for each, or give --partial to report the shards there"
        )
    return lines


def _merge_group(
    count: int, shards: Mapping[int, Mapping[str, Any]]
) -> tuple[dict[str, Any], list[int]]:
    """The shards of one ``count`` as one record, and the indexes of the missing shards."""
    latest = {i: d["runs"][d["latest"]] for i, d in shards.items() if d["latest"] in d["runs"]}
    if not latest:
        return {"format": RECORD_FORMAT, "latest": None, "runs": {}, "scorers": {}}, list(
            range(1, count + 1)
        )
    newest = max(latest, key=lambda i: run_time(shards[i]["latest"]))
    selection = latest[newest].get("selection", [])
    members = sorted(i for i, run in latest.items() if run.get("selection", []) == selection)
    missing = [i for i in range(1, count + 1) if i not in members]
    clips = {}
    dealt = deal(selection, count)
    for cid in selection:
        index = dealt[cid]
        if index in members and cid in latest[index]["clips"]:
            clips[cid] = latest[index]["clips"][cid]
    stamp = max(run_time(shards[i]["latest"]) for i in members)
    run_id = f"{stamp:x}-shards-of-{count}"
    head = dict(latest[newest])
    head.update(clips=clips, shard_count=count, selection=list(selection))
    out: dict[str, Any] = {
        "format": RECORD_FORMAT,
        "latest": run_id,
        "runs": {run_id: head},
        "scorers": {},
    }
    _merge_entries(out, [shards[i] for i in members], count)
    return out, missing


def _merge_entries(out: dict[str, Any], records: list[Mapping[str, Any]], count: int) -> None:
    """Per scorer and mode, the union of the shards' entries (items, rotations, clips seen)."""
    for data in records:
        for key, scorer in data["scorers"].items():
            merged = out["scorers"].setdefault(key, {"spec": scorer.get("spec"), "modes": {}})
            for mode, entry in scorer["modes"].items():
                seen = data["runs"].get(entry["run"], {}).get("clips", {})
                stamp = run_time(entry["run"])
                m = merged["modes"].get(mode)
                if m is None:
                    m = {"run": "", "items": {}, "_clips": {}, "_time": 0}
                    merged["modes"][mode] = m
                m["items"].update(entry["items"])
                m["_clips"].update(seen)
                m["_time"] = max(m["_time"], stamp)
                if "permute" in entry:
                    m["permute"] = entry["permute"]
                    rot = m.setdefault("rotations", {})
                    for r, items in entry.get("rotations", {}).items():
                        rot.setdefault(r, {}).update(items)
    for n, scorer in enumerate(out["scorers"].values()):
        for k, m in enumerate(scorer["modes"].values()):
            run_id = f"{m.pop('_time'):x}-shards-of-{count}-{n}-{k}"
            out["runs"][run_id] = {"clips": m.pop("_clips")}
            m["run"] = run_id


def _combine(records: list[Mapping[str, Any]], newest: Mapping[str, Any]) -> dict[str, Any]:
    """One record of ``records``: the latest run ``newest``'s, and per scorer and mode the
    entry of the newest run (scorers and modes in the order first recorded)."""
    out: dict[str, Any] = {
        "format": RECORD_FORMAT,
        "latest": newest["latest"],
        "runs": {newest["latest"]: newest["runs"][newest["latest"]]},
        "scorers": {},
    }
    for data in records:
        for key, scorer in data["scorers"].items():
            target = out["scorers"].setdefault(key, {"spec": scorer.get("spec"), "modes": {}})
            for mode, entry in scorer["modes"].items():
                have = target["modes"].get(mode)
                if have is not None and run_time(have["run"]) > run_time(entry["run"]):
                    continue
                target["modes"][mode] = entry
                out["runs"][entry["run"]] = data["runs"].get(entry["run"], {"clips": {}})
    return out
