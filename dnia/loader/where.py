"""Where ``load_dataset`` reads from: ``path``, ``data_dir``, ``$DNIA_DATA_DIR``, the download folder, the sample."""

from __future__ import annotations

import os
from pathlib import Path

from dnia.errors import DniaError, RootError
from dnia.loader.configs import DATASET_NAMES, SAMPLE_NAME
from dnia.paths import ENV_DATA_DIR, data_dir_candidates, download_dir, sample_root
from dnia.root import open_root


def find_root(path: str | os.PathLike = "dnia", data_dir: str | os.PathLike | None = None) -> Path:
    """The root folder ``load_dataset(path, data_dir=...)`` reads.

    Raises
    ------
    RootError
        When no DNIA copy is found; the message says where it looked and how
        to get one.
    """

    spec = os.fspath(path)
    if spec == SAMPLE_NAME:
        if data_dir is not None:
            raise DniaError(
                f"load_dataset({SAMPLE_NAME!r}) reads the embedded sample; drop data_dir"
            )
        return _checked(sample_root(), "the embedded sample")
    if spec in DATASET_NAMES:
        candidates = data_dir_candidates(data_dir)
        for how, where in candidates:
            if how == "dnia download" and not (where / "annotation.csv").is_file():
                continue
            return _checked(where, how)
        raise RootError(
            "DNIA not found: no data_dir given, "
            f"{ENV_DATA_DIR} is not set and {download_dir()} holds no annotation.csv; "
            "run 'dnia download' to fetch the release, or point data_dir= (or "
            f"{ENV_DATA_DIR}) at a copy you have (a folder with annotation.csv and audio/); "
            f"load_dataset({SAMPLE_NAME!r}) loads the sample that ships with dnia"
        )
    p = Path(spec)
    if data_dir is not None:
        raise DniaError(
            f"load_dataset({spec!r}, data_dir=...): give the DNIA root either as path or as "
            "data_dir, not both"
        )
    if not p.exists() and not spec.startswith((".", "/", "~")) and os.sep not in spec:
        raise DniaError(
            f"load_dataset({spec!r}): not a DNIA name ('dnia', {SAMPLE_NAME!r}) and no such "
            "folder; pass 'dnia' with data_dir=, or the path of a DNIA root"
        )
    return _checked(p, "path")


def _checked(where: Path, how: str) -> Path:
    where = where.expanduser()
    if (
        not (where / "annotation.csv").is_file()
        and (where / "README.md").is_file()
        and (where / "data").is_dir()
    ):
        raise RootError(
            f"{where} ({how}): not a DNIA root but looks like a 'dnia export --format hf' "
            f"folder; load it with datasets.load_dataset({str(where)!r})"
        )
    try:
        return Path(open_root(where).path)
    except RootError as exc:
        if how == "path":
            raise
        raise RootError(f"{exc} (found through {how})") from None
