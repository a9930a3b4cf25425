"""Archives crafted by the tests: release-like layouts and every kind of unsafe entry.

Audio comes from :func:`tests.synth.speech_like` (known level, known length);
nothing here comes from the DNIA release.
"""

from __future__ import annotations

import io
import stat
import tarfile
import warnings
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path

import soundfile as sf

from tests.synth import speech_like


def wav_bytes(
    seconds: float = 0.5, sr: int = 16000, *, seed: int = 0, peak_dbfs: float = -2.0
) -> bytes:
    """A mono PCM-16 WAV of a speech-like signal peaking at ``peak_dbfs``."""
    buf = io.BytesIO()
    sf.write(
        buf,
        speech_like(seconds, sr, peak_dbfs=peak_dbfs, seed=seed),
        sr,
        subtype="PCM_16",
        format="WAV",
    )
    return buf.getvalue()


def clips(names: Iterable[str], folder: str = "", **kwargs) -> dict[str, bytes]:
    """``{folder + name: wav bytes}`` for each audio name, each a different signal."""
    return {f"{folder}{n}": wav_bytes(seed=i, **kwargs) for i, n in enumerate(names)}


def make_zip(
    path: Path,
    files: Mapping[str, bytes] | Iterable[tuple[str, bytes]],
    *,
    modes: Mapping[str, int] | None = None,
    encrypted: Iterable[str] = (),
    compression: int = zipfile.ZIP_DEFLATED,
) -> Path:
    """A zip of ``files`` (entry name -> bytes, or (name, bytes) pairs so a name may
    repeat), written in order.

    ``modes`` gives an entry Unix mode bits (``stat.S_IFLNK | 0o777`` makes a
    symbolic link, as Info-ZIP stores one); ``encrypted`` sets the encryption
    flag of the named entries.  Repeated names are written as given.
    """
    modes = modes or {}
    encrypted = set(encrypted)
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns about duplicate names
        with zipfile.ZipFile(path, "w", compression=compression) as zf:
            for name, data in files.items() if isinstance(files, Mapping) else files:
                info = zipfile.ZipInfo(name, date_time=(2024, 3, 27, 12, 0, 0))
                info.compress_type = compression
                info.create_system = 3
                mode = modes.get(name, stat.S_IFREG | 0o644)
                info.external_attr = mode << 16
                zf.writestr(info, data)
    if encrypted:
        _set_encrypted_flag(path, encrypted)
    return path


def _set_encrypted_flag(path: Path, names: set[str]) -> None:
    """Set bit 0 (encrypted) of the general-purpose flags of ``names``, in the local
    headers and the central directory (zipfile cannot write encrypted entries)."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            if info.filename in names:
                data[info.header_offset + 6] |= 0x1
    pos = data.find(b"PK\x01\x02")
    while pos != -1:
        n = int.from_bytes(data[pos + 28 : pos + 30], "little")
        if data[pos + 46 : pos + 46 + n].decode() in names:
            data[pos + 8] |= 0x1
        pos = data.find(b"PK\x01\x02", pos + 4)
    path.write_bytes(bytes(data))


def make_tar(
    path: Path,
    files: Mapping[str, bytes] | Iterable[tuple[str, bytes]],
    *,
    mode: str = "w:gz",
    special: Iterable[tarfile.TarInfo] = (),
) -> Path:
    """A tar of ``files`` plus ``special`` members (links, devices, FIFOs) with no data."""
    path.parent.mkdir(parents=True, exist_ok=True)
    items = files.items() if isinstance(files, Mapping) else files
    with tarfile.open(path, mode) as tf:
        for name, data in items:
            ti = tarfile.TarInfo(name)
            ti.size = len(data)
            ti.mtime = 1711540800
            tf.addfile(ti, io.BytesIO(data))
        for ti in special:
            tf.addfile(ti)
    return path


def tar_member(name: str, type_: bytes, linkname: str = "") -> tarfile.TarInfo:
    """A tar member of a special type (``tarfile.SYMTYPE``, ``LNKTYPE``, ``CHRTYPE``...)."""
    ti = tarfile.TarInfo(name)
    ti.type = type_
    ti.linkname = linkname
    ti.mtime = 1711540800
    return ti
