"""Detect the format of an AIS file from its content (never from its name alone)."""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

from ais_follow.errors import InputError
from ais_follow.ingest.readers.compression import (
    DECOMPRESSION_ERRORS,
    SPREADSHEET_HINT,
    open_binary,
)

OLE2_MAGIC = b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1"
"""First bytes of an OLE2 compound file: an Excel 97-2003 workbook (.xls)."""

FORMATS = ("auto", "nmea", "dma", "marinecadastre", "csv", "parquet")
SNIFF_BYTES = 1 << 16
MAX_LEADING_LINES = 1000
"""How many comment and blank lines may precede a CSV header."""


@dataclass(frozen=True)
class CsvHeader:
    """Where a CSV file's header is, and what precedes it.

    Parameters
    ----------
    fields
        The column names.
    line
        1-based line number of the header.
    comments, blanks
        Comment lines (``#``) and blank lines before the header.
    delimiter
        The field separator (:data:`DELIMITERS`), the one that splits the header into most
        fields.
    decimal_comma
        Numbers are written with a decimal comma (``50,1``): the separator is not a comma,
        and the lines after the header have numbers with a comma and none with a point.
    """

    fields: list[str]
    line: int
    comments: int
    blanks: int
    delimiter: str = ","
    decimal_comma: bool = False


DELIMITERS = (",", ";", "\t", "|")
"""Field separators a CSV header is tried with (the first wins a tie): comma, semicolon (as
Kystverket and many European exports write), tab, pipe."""


def _fields(text: str, delimiter: str = ",") -> list[str]:
    """The CSV fields of one line; a line csv cannot split (e.g. a bare CR) is one field."""
    try:
        return next(csv.reader([text], delimiter=delimiter), [])
    except csv.Error:
        return [text]


def _delimiter(text: str) -> str:
    """The separator of :data:`DELIMITERS` that splits ``text`` into the most fields."""
    return max(DELIMITERS, key=lambda d: (len(_fields(text, d)), -DELIMITERS.index(d)))


_COMMA_NUMBER = re.compile(r"^\s*[-+]?\d+,\d+\s*$")
_POINT_NUMBER = re.compile(r"^\s*[-+]?\d*\.\d+\s*$")
DECIMAL_SAMPLE_LINES = 50
"""How many lines after a CSV header are looked at for decimal commas."""


def _decimal_comma(rows: list[str], delimiter: str) -> bool:
    """Whether the ``rows`` after a header write numbers with a decimal comma."""
    if delimiter == ",":
        return False
    fields = [f for row in rows[:DECIMAL_SAMPLE_LINES] for f in _fields(row, delimiter)]
    commas = any(_COMMA_NUMBER.match(f) for f in fields)
    return commas and not any(_POINT_NUMBER.match(f) for f in fields)


def _field_count(text: str) -> int:
    return len(_fields(text, _delimiter(text)))


def locate_header(head: bytes) -> CsvHeader | None:
    """Find the header of a CSV file in its first bytes, past comment and blank lines.

    A line starting with ``#`` is a comment unless it has as many fields (more than one) as
    the first line after it that is neither blank nor ``#``: the Danish Maritime Authority
    header itself starts with ``# Timestamp,``.

    Parameters
    ----------
    head
        The file's first bytes (decompressed).

    Returns
    -------
    CsvHeader or None
        The header, or ``None`` when the first bytes hold no candidate line.
    """
    lines = [
        line.decode("utf-8-sig" if i == 0 else "utf-8", errors="replace").rstrip("\r")
        for i, line in enumerate(head.split(b"\n")[:MAX_LEADING_LINES])
    ]
    comments = blanks = 0
    for index, line in enumerate(lines):
        if not line.strip():
            blanks += 1
            continue
        if line.lstrip().startswith("#"):
            after = next((x for x in lines[index + 1 :] if x.strip() and x[:1] != "#"), None)
            count = _field_count(line)
            if count < 2 or (after is not None and _field_count(after) != count):
                comments += 1
                continue
        delimiter = _delimiter(line)
        after = [x for x in lines[index + 1 :] if x.strip() and not x.lstrip().startswith("#")]
        decimal_comma = _decimal_comma(after, delimiter)
        fields = _fields(line, delimiter)
        return CsvHeader(fields, index + 1, comments, blanks, delimiter, decimal_comma)
    return None


def _head(path: Path) -> bytes:
    if not path.exists():
        raise InputError(path, "no such file")
    if path.is_dir():
        raise InputError(path, "is a folder, not a file")
    try:
        with open_binary(path) as handle:
            return handle.read(SNIFF_BYTES)
    except DECOMPRESSION_ERRORS as exc:
        raise InputError(path, f"cannot read: {exc}") from exc


def detect_format(path: str | Path) -> str:
    """Return the format of ``path``: ``nmea``, ``dma``, ``marinecadastre``, ``csv`` or ``parquet``.

    Parameters
    ----------
    path
        The file to look at; its first 64 KiB are read (decompressed: gzip, bzip2, xz, zstd).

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
    if head.startswith(OLE2_MAGIC):
        raise InputError(
            path, f"an Excel 97-2003 workbook (.xls), not an AIS file: {SPREADSHEET_HINT}"
        )
    if not head.strip():
        raise InputError(path, "empty file")
    lines = [line.strip() for line in head.splitlines() if line.strip()][:200]
    if any(b"VDM," in line or b"VDO," in line for line in lines):
        return "nmea"
    found = locate_header(head)
    if found is not None:
        names = {name.strip().lower() for name in found.fields}
        if "mmsi" in names and "type of mobile" in names and "# timestamp" in names:
            return "dma"
        if "mmsi" in names and "basedatetime" in names:
            return "marinecadastre"
        if "mmsi" in names and "base_date_time" in names:
            return "marinecadastre"
        if {"MMSI", "LAT", "LON"} <= {name.strip() for name in found.fields}:
            return "marinecadastre"  # its classic columns, but no BaseDateTime: say so by name
        if len(found.fields) > 1:
            return "csv"
    raise InputError(
        path,
        "unknown format: not Parquet, no !AIVDM/!AIVDO sentences, and no CSV header; "
        f"pass --format (one of {', '.join(FORMATS[1:])})",
    )
