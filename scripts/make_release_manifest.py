"""Generate the repository's top-level ``data_manifest.csv`` from a copy of the release annotation.

Usage::

    python scripts/make_release_manifest.py [ANNOTATION_CSV] [--out data_manifest.csv]

The default input is ``../shared/dnia/annotation.csv`` (the full release,
commit 75869bc).  The manifest carries identifiers, LU/VU and a checksum of
each clip's annotation row (:meth:`dnia.sources.ClipRecord.content_sha256`),
never the annotation's text; its audio columns stay empty because the audio
is a separate download whose files the toolkit has not seen.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dnia import manifest
from dnia.sources import read_annotation

REPO = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "annotation", nargs="?", default=str(REPO.parent / "shared/dnia/annotation.csv")
    )
    ap.add_argument("--out", default=str(REPO / "data_manifest.csv"))
    args = ap.parse_args(argv)
    records = read_annotation(args.annotation)
    rows = [manifest.row_for(r, None) for r in records]
    manifest.write(args.out, rows)
    print(f"wrote {args.out}: {len(rows)} clips", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
