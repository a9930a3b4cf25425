"""Writing an answer's body to the partial file: hashed as it streams, a progress bar, disk space."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import shutil
from pathlib import Path
from typing import Any

from dnia.download.errors import DownloadError


def drop_reason(exc: BaseException) -> str:
    """Why a request failed or a connection dropped, in a few words (else the error's type)."""
    text = repr(exc)
    for needle, reason in (
        ("Name or service not known", "DNS lookup failed"),
        ("Temporary failure in name resolution", "DNS lookup failed"),
        ("nodename nor servname", "DNS lookup failed"),
        ("getaddrinfo failed", "DNS lookup failed"),
        ("NameResolution", "DNS lookup failed"),
        ("Connection refused", "connection refused"),
        ("Network is unreachable", "network unreachable"),
        ("No route to host", "no route to host"),
        ("timed out", "timed out"),
        ("Timeout", "timed out"),
        ("CERTIFICATE_VERIFY_FAILED", "TLS certificate verification failed"),
        ("IncompleteRead", "connection dropped mid-transfer"),
        ("Connection broken", "connection dropped mid-transfer"),
        ("Connection reset", "connection reset"),
    ):
        if needle in text:
            return reason
    return type(exc).__name__


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def hash_prefix(path: Path) -> tuple[Any, int]:
    """A sha256 hasher fed with the file ``path``, and its size in bytes."""
    h = hashlib.sha256()
    n = 0
    with path.open("rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
            n += len(block)
    return h, n


def check_space(folder: Path, needed: int, what: str) -> None:
    """Raise :class:`DownloadError` when ``folder`` has less than ``needed`` bytes free."""
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    if needed > free:
        raise DownloadError(
            f"not enough free space in {folder} for {what}: {_mb(needed)} more needed, "
            f"{_mb(free)} free"
        )


def receive_body(
    partial: Path,
    mode: str,
    head: bytes,
    stream: Any,
    hasher: Any,
    have: int,
    total: int | None,
    what: str,
    show_progress: bool | None,
    retryable: tuple[type[BaseException], ...],
) -> int | str:
    """Write the body to ``partial``; the final size, or the reason the connection dropped."""
    from dnia.progress import (
        progress_bar,  # deferred: tqdm, which 'dnia download --help' does not load
    )

    bar = progress_bar(
        total=total,
        unit="B",
        desc=what,
        enabled=show_progress,
        initial=have,
        unit_scale=True,
        unit_divisor=1024,
    )
    try:
        with partial.open(mode) as fh:
            try:
                block = head
                while True:
                    if block:
                        fh.write(block)
                        hasher.update(block)
                        have += len(block)
                        bar.update(len(block))
                    try:
                        block = next(stream)
                    except StopIteration:
                        break
            except retryable as exc:
                fh.flush()
                return f"{drop_reason(exc)} after {have} bytes"
            finally:
                with contextlib.suppress(OSError):
                    fh.flush()
                    os.fsync(fh.fileno())
    except OSError as exc:
        if exc.errno == errno.ENOSPC:
            raise DownloadError(
                f"no space left on the device writing {partial} ({have} bytes of {what} kept; "
                "free some space and run again to resume)"
            ) from None
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            raise DownloadError(f"{partial}: not writable ({exc.strerror})") from None
        raise
    finally:
        bar.close()
    return have
