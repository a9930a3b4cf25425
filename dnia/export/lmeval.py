"""``dnia export --format lm-eval``: an lm-evaluation-harness task folder.

For each prompt mode (default: those that need no model output, see
:func:`dnia.loader.default_prompt_modes`) the folder holds a group and two
``multiple_choice`` tasks, one per uncertainty type::

    OUT/dnia_<mode>.yaml        group dnia_<mode>: acc over both, weighted by size
    OUT/dnia_<mode>_lu.yaml     task dnia_<mode>_lu: the LU clips
    OUT/dnia_<mode>_vu.yaml     task dnia_<mode>_vu: the VU clips
    OUT/data/dnia_<mode>_<lu|vu>.jsonl
    OUT/dnia_lmeval_utils.py    reads the data next to it (custom_dataset)
    OUT/README.md               how to run it

A task's context is the paper's prompt (:mod:`dnia.prompting.prompts`): the
system prompt as the task ``description`` followed by the prompt shape
ending in ``Answer:``; the choices are the letters ``A``..``E`` after a
space, so lm-eval scores the continuations ``" A"`` .. ``" E"``, the tokens
the paper read the next-token probabilities of.  ``acc`` is the paper's
winning rate (the model's top letter equals the human label); the group
gives it over all clips and the subtasks per LU and VU.  Run it with::

    lm-eval run --model hf --model_args pretrained=MODEL --tasks dnia_transcript --include_path OUT

lm-eval's ``--limit N`` applies to each task, so it evaluates the first N
clips of each LU/VU subtask.  Each subtask holds its clips in annotation
order (whatever the splits), so those are the clips ``dnia eval --limit N``
evaluates (:mod:`dnia.eval.run.selection`).

The folder may be moved: the data are found next to ``dnia_lmeval_utils.py``.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path
from typing import Any

import yaml

from dnia.clips_table import lacking, lacking_line
from dnia.errors import DniaError
from dnia.export.built import concat_splits, load_built, uncertainty_names
from dnia.export.folder import ExportResult, check_out, staged_folder
from dnia.prompting.prompts import JOIN, SCORING_SYSTEM_PROMPT
from dnia.root import Root, open_root
from dnia.vocabulary import LETTERS

UTILS_MODULE = "dnia_lmeval_utils"
TEST_SPLIT = "test"


def task_slug(mode: str) -> str:
    """A task-name fragment for a mode name: ``cues-noreason[pitch]`` -> ``cues_noreason_pitch``."""
    slug = re.sub(r"[^0-9A-Za-z]+", "_", mode).strip("_").lower()
    return slug or "mode"


def _yaml(data: dict[str, Any]) -> str:
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=100)


def task_yaml(task: str, description: str) -> str:
    """The YAML of one ``multiple_choice`` task reading its data through the utils module."""
    body = {
        "task": task,
        "dataset_path": "json",
        "output_type": "multiple_choice",
        "test_split": TEST_SPLIT,
        "description": description,
        "doc_to_text": "user",
        "doc_to_choice": list(LETTERS),
        "doc_to_target": "label",
        "target_delimiter": " ",
        "metric_list": [{"metric": "acc", "aggregation": "mean", "higher_is_better": True}],
        "metadata": {"version": 1.0},
    }
    return _yaml(body) + f"custom_dataset: !function {UTILS_MODULE}.{task}\n"


def group_yaml(group: str, tasks: list[str]) -> str:
    """The YAML of a group whose ``acc`` is the size-weighted mean over ``tasks``."""
    return _yaml(
        {
            "group": group,
            "task": tasks,
            "aggregate_metric_list": [
                {"metric": "acc", "aggregation": "mean", "weight_by_size": True}
            ],
            "metadata": {"version": 1.0},
        }
    )


UTILS_SOURCE = '''"""Data of the DNIA lm-eval tasks (written by ``dnia export --format lm-eval``).

Each task's ``custom_dataset`` is one function below; it reads
``data/<task>.jsonl`` next to this file, so the folder can be moved.
"""

import json
from pathlib import Path

import datasets

HERE = Path(__file__).resolve().parent


def _load(task):
    with (HERE / "data" / f"{task}.jsonl").open(encoding="utf-8") as fh:
        rows = [json.loads(line) for line in fh if line.strip()]
    return datasets.DatasetDict({"test": datasets.Dataset.from_list(rows)})
'''


def _utils_source(tasks: list[str]) -> str:
    funcs = "".join(f"\n\ndef {t}(**kwargs):\n    return _load({t!r})\n" for t in tasks)
    return UTILS_SOURCE + funcs


def _readme(groups: dict[str, str], out_name: str) -> str:
    first = next(iter(groups))
    rows = "\n".join(f"| `{g}` | `{m}` |" for g, m in groups.items())
    return f"""# DNIA tasks for lm-evaluation-harness

Written by `dnia export --format lm-eval`. Each group is one prompt mode of the
paper ("Beyond Text", TMLR 2024); `acc` is the winning rate (the model's most
probable letter among " A".." E" equals the human label), over all clips for
the group and per LU / VU for its two subtasks.

| group | prompt mode |
| --- | --- |
{rows}

Run (lm-eval 0.4.13 spelling; `lm_eval` and the legacy form without `run` work too):

    lm-eval run --model hf --model_args pretrained=MODEL --tasks {first} --include_path {out_name}

The system prompt is each task's `description`; with `--apply_chat_template`
lm-eval sends it as the system message.

`--limit N` applies to each subtask: lm-eval then evaluates the first N clips
of each LU/VU group in annotation order, the clips `dnia eval --limit N`
evaluates.
"""


def export_lmeval(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    modes: list[str] | None = None,
    split: str | None = None,
    force: bool = False,
    votes_path: str | os.PathLike | None = None,
    keep_unheard: bool = False,
    rho: str = "votes",
    jobs: int | None = 1,
    **_: Any,
) -> ExportResult:
    """Write the lm-eval task folder for the DNIA root ``root`` (see the module docstring).

    Parameters
    ----------
    modes:
        Prompt modes; default those that need no model output.
    split:
        Only the clips of this split (default: every clip, as the paper).
    """
    opened = open_root(root)
    rootp = Path(opened.path).resolve()
    outp = check_out(out, rootp, force=force, reads=[votes_path])
    both = load_built(
        rootp,
        ["clips", "prompts"],
        votes_path=votes_path,
        keep_unheard=keep_unheard,
        rho=rho,
        prompt_modes=modes,
        jobs=jobs,
    )
    check_ready(opened, both["clips"], split)
    built = both["prompts"]
    rows = _prompt_rows(built, split, rootp)
    # Annotation order within each task (the splits come one after another), so lm-eval's
    # --limit N takes the clips dnia eval --limit N takes: the first N of each LU/VU group.
    order = {rec.clip_id: i for i, rec in enumerate(opened.records())}
    rows.sort(key=lambda row: order.get(row["clip_id"], len(order)))
    by_task, groups, members = _tasks(rows)
    result = ExportResult(out=outp, format="lm-eval", notes=[t for _, t in built.messages])
    with staged_folder(outp) as tmp:
        _write_folder(tmp, by_task, groups, members, outp.name, result)
    return result


def check_ready(opened: Root, clips: Any, split: str | None) -> None:
    """Refuse, in one line, a task over clips that lack a transcription, type, label or choices.

    ``clips`` is the built ``clips`` config (its ``label`` holds the votes'
    majority where the annotation has none); with ``split``, only its clips count.

    Raises
    ------
    DniaError
        Naming the first clips and, for each thing missing, what supplies it.
    """
    table = clips.splits[split] if split in clips.splits else concat_splits(clips)
    label_rows = {row["clip_id"]: row for row in table.to_pylist()}
    missing: dict[str, list[str]] = {}
    for rec in opened.records():
        if rec.clip_id in label_rows:
            for what in lacking(rec, label_rows[rec.clip_id]):
                missing.setdefault(what, []).append(rec.clip_id)
    if missing:
        raise DniaError(
            f"{opened.annotation_path}: cannot export an lm-eval task: " + lacking_line(missing)
        )


def _prompt_rows(built: Any, split: str | None, rootp: Path) -> list[dict[str, Any]]:
    """The rows of the ``prompts`` config: of ``split``, or of every split."""
    if split is not None:
        if split not in built.splits:
            raise DniaError(
                f"split {split!r} not in {rootp}; its splits are {', '.join(built.splits)}"
            )
        table = built.splits[split]
    else:
        table = concat_splits(built)
    rows = table.to_pylist()
    if not rows:
        raise DniaError(f"{rootp}: no prompts to export (no clips in the chosen split)")
    return rows


def _tasks(
    rows: list[dict[str, Any]],
) -> tuple[dict[str, list[dict[str, Any]]], dict[str, str], dict[str, list[str]]]:
    """The docs of each task, the prompt mode of each group, and the tasks of each group."""
    kinds = uncertainty_names([r["uncertainty"] for r in rows])
    by_task: dict[str, list[dict[str, Any]]] = {}
    groups: dict[str, str] = {}
    members: dict[str, list[str]] = {}
    for row, kind in zip(rows, kinds):
        group = f"dnia_{task_slug(row['mode'])}"
        task = f"{group}_{kind.lower()}"
        groups.setdefault(group, row["mode"])
        if task not in members.setdefault(group, []):
            members[group].append(task)
        by_task.setdefault(task, []).append(
            {
                "clip_id": row["clip_id"],
                "mode": row["mode"],
                "uncertainty": kind,
                "user": row["user"],
                "choices": row["choices"],
                "answer": row["answer"],
                "label": row["label"],
                "label_distribution": row["label_distribution"],
            }
        )
    return by_task, groups, members


def _write_folder(
    tmp: Path,
    by_task: dict[str, list[dict[str, Any]]],
    groups: dict[str, str],
    members: dict[str, list[str]],
    out_name: str,
    result: ExportResult,
) -> None:
    """Write the tasks' data and YAML, the groups, the utils module and the README into ``tmp``."""
    description = SCORING_SYSTEM_PROMPT + JOIN
    (tmp / "data").mkdir()
    for task, docs in by_task.items():
        with (tmp / "data" / f"{task}.jsonl").open("w", encoding="utf-8") as fh:
            for d in docs:
                fh.write(json.dumps(d, ensure_ascii=False) + "\n")
        (tmp / f"{task}.yaml").write_text(task_yaml(task, description), encoding="utf-8")
        result.files += [f"data/{task}.jsonl", f"{task}.yaml"]
        result.counts[task] = len(docs)
    for group, tasks in members.items():
        (tmp / f"{group}.yaml").write_text(group_yaml(group, tasks), encoding="utf-8")
        result.files.append(f"{group}.yaml")
    (tmp / f"{UTILS_MODULE}.py").write_text(_utils_source(list(by_task)), encoding="utf-8")
    (tmp / "README.md").write_text(_readme(groups, out_name), encoding="utf-8")
    result.files += [f"{UTILS_MODULE}.py", "README.md"]
