"""Detect the format of an AIS file from its content (never from its name alone)."""

from __future__ import annotations

import bz2
import gzip
from pathlib import Path

from ais_follow.errors import InputError

FORMATS = ("auto", "nmea", "dma", "marinecadastre", "csv", "parquet")
SNIFF_BYTES = 1 << 16


def _head(path: Path) -> bytes:
    if not path.exists():
        raise InputError(path, "no such file")
    if path.is_dir():
        raise InputError(path, "is a folder, not a file")
    try:
        with path.open("rb") as handle:
            raw = handle.read(SNIFF_BYTES)
        if raw[:2] == b"\x1f\x8b":
            with gzip.open(path, "rb") as handle:
                raw = handle.read(SNIFF_BYTES)
        elif raw[:3] == b"BZh":
            with bz2.open(path, "rb") as handle:
                raw = handle.read(SNIFF_BYTES)
    except (OSError, EOFError) as exc:
        raise InputError(path, f"cannot read: {exc}") from exc
    return raw


def detect_format(path: str | Path) -> str:
    """Return the format of ``path``: ``nmea``, ``dma``, ``marinecadastre``, ``csv`` or ``parquet``.

    Parameters
    ----------
    path
        The file to look at; its first 64 KiB are read (decompressed if gzip or bzip2).

    Returns
    -------
    str
        The format name.

    Raises
    ------
    InputError
        If the file is missing, unreadable, empty or of no known format.
    """
    path = Path(path)
    head = _head(path)
    if head.startswith(b"PAR1"):
        return "parquet"
    if not head.strip():
        raise InputError(path, "empty file")
    lines = [line.strip() for line in head.splitlines()[:200] if line.strip()]
    if any(b"VDM," in line or b"VDO," in line for line in lines):
        return "nmea"
    header = lines[0].decode("utf-8-sig", errors="replace").lower()
    if "timestamp" in header and "type of mobile" in header and "mmsi" in header:
        return "dma"
    if "basedatetime" in header and "mmsi" in header:
        return "marinecadastre"
    if b"," in lines[0] or b";" in lines[0]:
        return "csv"
    raise InputError(
        path,
        "unknown format: not Parquet, no !AIVDM/!AIVDO sentences, and no CSV header; "
        f"pass --format (one of {', '.join(FORMATS[1:])})",
    )
