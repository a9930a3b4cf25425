"""The YAML front matter of an ``hf`` export's card: the Hub's metadata and ``dataset_info``.

What the Hub's own cards carry (:func:`metadata`): ``pretty_name``,
``license``, ``language``, the creators, ``multilinguality``,
``size_categories``, ``source_datasets``, the task categories and ids, the
``configs:`` block ``datasets`` reads and a complete ``dataset_info`` per
config, built with ``datasets``' own classes (:func:`dataset_infos`) so that
``datasets.load_dataset`` reads it back: the features from the exported
tables' schemas, the rows and bytes per split, ``download_size`` and
``dataset_size``.  What differs by origin (:mod:`dnia.export.card_origin`) is
:data:`ORIGIN_META`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from dnia.errors import DniaError
from dnia.export.card_origin import OTHER, RELEASE, SAMPLE, Origin

#: The YAML metadata that differs by origin (the Hub's vocabulary for each field).
ORIGIN_META: dict[str, dict[str, Any]] = {
    RELEASE: {
        "pretty_name": "DNIA: Disfluent Navigational Instruction Audio",
        "license": "apache-2.0",
        # LU/VU tags by the authors, the answers by a listening study.
        "annotations_creators": ["expert-generated", "crowdsourced"],
        # Instructions spoken by volunteers, options written by an LLM.
        "language_creators": ["crowdsourced", "machine-generated"],
        "source_datasets": ["original"],
        "tags": [],
    },
    SAMPLE: {
        "pretty_name": "DNIA sample: synthetic espeak-ng speech in the DNIA layout",
        "license": "apache-2.0",
        # Options and answers written by the toolkit's authors.
        "annotations_creators": ["expert-generated"],
        # Text written by the toolkit's authors, speech synthesised by espeak-ng.
        "language_creators": ["expert-generated", "machine-generated"],
        "source_datasets": ["original"],
        "tags": ["synthetic", "espeak-ng"],
    },
    OTHER: {
        "pretty_name": "A dataset in the DNIA layout",
        "license": "unknown",
        "annotations_creators": ["other"],
        "language_creators": ["other"],
        "source_datasets": ["original"],
        "tags": [],
    },
}

#: The YAML metadata every export carries.
COMMON_META: dict[str, Any] = {
    "language": ["en"],
    "multilinguality": ["monolingual"],
    "task_categories": ["multiple-choice", "audio-classification"],
    "task_ids": ["multiple-choice-qa", "audio-intent-classification"],
    "tags": [
        "speech",
        "disfluency",
        "uncertainty",
        "prosody",
        "robot-navigation",
        "human-robot-interaction",
    ],
}


def _size_category(n: int) -> str:
    if n < 1000:
        return "n<1K"
    if n < 10_000:
        return "1K<n<10K"
    return "10K<n<100K"


def _parquet_bytes(table: pa.Table) -> int:
    """Bytes of the Parquet shards :mod:`dnia.export.hf` writes for ``table`` (not written)."""

    from dnia.export.hf import AUDIO_ROW_GROUP, shards  # cycle: hf imports card, card this

    group = AUDIO_ROW_GROUP if "audio" in table.column_names else None
    total = 0
    for part in shards(table):
        sink = pa.MockOutputStream()
        pq.write_table(part, sink, row_group_size=group)
        total += sink.size()
    return total


def dataset_infos(
    built: Mapping[str, Any],
    data_files: Mapping[str, Mapping[str, str]],
    folder: Path | None = None,
) -> Any:
    """A ``datasets.DatasetInfosDict``: per config its features, splits and sizes.

    Features come from the Parquet files' schemas where ``folder`` (the export
    folder being written) is given, else from the tables being exported (the
    same schema).  ``num_bytes`` of a split is its Arrow size in memory (as
    ``push_to_hub`` records it), ``download_size`` the Parquet files' bytes
    (measured in ``folder``, else by serialising the shards without writing
    them), ``dataset_size`` the sum of ``num_bytes``.

    Raises
    ------
    DniaError
        When ``folder`` lacks a split's Parquet files.
    """
    import datasets  # deferred: datasets
    from datasets.info import DatasetInfosDict  # deferred: datasets

    infos = {}
    for name, b in built.items():
        splits = datasets.SplitDict()
        download = 0
        schema = next(iter(b.splits.values())).schema
        for split, table in b.splits.items():
            splits.add(
                datasets.SplitInfo(name=split, num_bytes=table.nbytes, num_examples=table.num_rows)
            )
            if folder is None:
                download += _parquet_bytes(table)
                continue
            files = sorted(Path(folder).glob(data_files[name][split]))
            if not files:
                raise DniaError(
                    f"{folder}: no Parquet file matches {data_files[name][split]} "
                    f"(config {name}, split {split})"
                )
            download += sum(f.stat().st_size for f in files)
            schema = pq.read_schema(files[0])
        infos[name] = datasets.DatasetInfo(
            features=datasets.Features.from_arrow_schema(schema),
            splits=splits,
            download_size=download,
            dataset_size=sum(s.num_bytes for s in splits.values()),
        )
    return DatasetInfosDict(infos)


def metadata(
    built: Mapping[str, Any],
    data_files: Mapping[str, Mapping[str, str]],
    origin: Origin,
    folder: Path | None = None,
) -> Any:
    """The card's metadata as a ``huggingface_hub.DatasetCardData``.

    Parameters
    ----------
    built:
        Config name -> the built config being exported (its splits' tables).
    data_files:
        Config -> split -> path pattern relative to the export folder.
    origin:
        Where the clips come from (:func:`identify`).
    folder:
        The export folder holding the Parquet files, where already written.
    """
    from huggingface_hub import DatasetCardData  # deferred: huggingface_hub (with datasets)

    own = ORIGIN_META[origin.kind]
    configs = []
    for name, splits in data_files.items():
        entry: dict[str, Any] = {"config_name": name}
        if name == "clips":
            entry["default"] = True
        entry["data_files"] = [{"split": s, "path": p} for s, p in splits.items()]
        configs.append(entry)
    data = DatasetCardData(
        pretty_name=own["pretty_name"],
        license=own["license"],
        language=COMMON_META["language"],
        annotations_creators=own["annotations_creators"],
        language_creators=own["language_creators"],
        multilinguality=COMMON_META["multilinguality"],
        size_categories=[_size_category(origin.n_clips)],
        source_datasets=own["source_datasets"],
        task_categories=COMMON_META["task_categories"],
        task_ids=COMMON_META["task_ids"],
        tags=[*COMMON_META["tags"], *own["tags"]],
        configs=configs,
    )
    dataset_infos(built, data_files, folder).to_dataset_card_data(data)
    return data


def front_matter(
    built: Mapping[str, Any],
    data_files: Mapping[str, Mapping[str, str]],
    origin: Origin,
    folder: Path | None = None,
) -> str:
    """The card's YAML metadata (without the ``---`` fences), see :func:`metadata`."""
    return metadata(built, data_files, origin, folder).to_yaml()
