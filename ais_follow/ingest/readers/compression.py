"""Compressed inputs, recognised by their content (never by the file name alone).

gzip, bzip2, xz, Zstandard and ZIP are told apart by their magic bytes; every reader opens
its file through :func:`open_binary`, so a ``.csv``, an NMEA log or a renamed file is
decompressed the same way. A ZIP archive is read as the one file it holds (as the Danish
Maritime Authority and MarineCadastre publish their daily files, :func:`zip_member`).
Truncated or corrupt compressed data is an :class:`~ais_follow.errors.InputError` naming the
file (see :func:`decompression_failed`).
"""

from __future__ import annotations

import io
import lzma
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO

import pyarrow as pa

from ais_follow.errors import InputError

MAGIC: tuple[tuple[bytes, str], ...] = (
    (b"\x1f\x8b", "gzip"),
    (b"BZh", "bz2"),
    (b"\xfd7zXZ\x00", "xz"),
    (b"\x28\xb5\x2f\xfd", "zstd"),
    (b"PK\x03\x04", "zip"),
)
"""Leading bytes of each compression format and its name."""

DECOMPRESSION_ERRORS: tuple[type[BaseException], ...] = (
    EOFError,
    OSError,
    lzma.LZMAError,
    zlib.error,
    pa.ArrowInvalid,
    pa.ArrowIOError,
    zipfile.BadZipFile,
)
"""What a truncated or corrupt compressed stream raises while it is read."""


def compression_of(path: Path) -> str | None:
    """Name of the compression of ``path`` from its first bytes, or ``None`` for plain data.

    Parameters
    ----------
    path
        The file.

    Returns
    -------
    str or None
        ``"gzip"``, ``"bz2"``, ``"xz"``, ``"zstd"``, ``"zip"`` or ``None``.
    """
    try:
        with path.open("rb") as handle:
            head = handle.read(8)
    except OSError as exc:
        raise InputError(path, f"cannot open: {exc.strerror or exc}") from exc
    return _codec_of(head)


def _codec_of(head: bytes) -> str | None:
    """The compression whose magic bytes (:data:`MAGIC`) ``head`` starts with, or ``None``."""
    return next((name for magic, name in MAGIC if head.startswith(magic)), None)


def open_binary(path: Path) -> BinaryIO:
    """Open ``path`` for buffered binary reading, decompressing by content.

    Parameters
    ----------
    path
        The file.

    Returns
    -------
    typing.BinaryIO
        A file object with ``read`` and line iteration (pyarrow's decoders for gzip, bzip2
        and Zstandard; Python's :mod:`lzma` for xz, which Arrow has no codec for, and
        :mod:`zipfile` for the one file of a ZIP archive, :func:`zip_member`).
    """
    codec = compression_of(path)
    if codec == "zip":
        return _open_zip_member(path)
    if codec == "xz":
        try:
            return lzma.open(path, "rb")  # type: ignore[return-value]
        except OSError as exc:
            raise InputError(path, f"cannot open: {exc}") from exc
    return io.BufferedReader(arrow_stream(path))  # type: ignore[arg-type]


def arrow_stream(path: Path) -> pa.NativeFile:
    """Open ``path`` as an Arrow input stream (for pyarrow's CSV reader), decompressed by content.

    Parameters
    ----------
    path
        The file.

    Returns
    -------
    pyarrow.NativeFile
        The stream (Arrow's own decoders; xz through Python's :mod:`lzma`).
    """
    codec = compression_of(path)
    if codec == "zip":
        return pa.PythonFile(_open_zip_member(path), mode="r")
    try:
        if codec == "xz":
            return pa.PythonFile(lzma.open(path, "rb"), mode="r")
        return pa.input_stream(str(path), compression=codec)
    except (OSError, pa.ArrowException) as exc:
        raise InputError(path, f"cannot open: {exc}") from exc


ZIP_METADATA_PREFIXES = ("__MACOSX/",)
"""Members of a ZIP archive that are an archiver's metadata, not data (with ``._`` files)."""


def zip_member(path: Path) -> zipfile.ZipInfo:
    """The one file a ZIP archive holds, which is read as the input.

    Folders and an archiver's metadata (``__MACOSX/``, ``._`` files) do not count.

    Parameters
    ----------
    path
        The archive.

    Raises
    ------
    InputError
        Where the archive cannot be read, or holds no file or more than one: the error names
        the archive and its files (unpack it and pass them, or their folder).
    """
    try:
        with zipfile.ZipFile(path) as archive:
            return _single_member(path, archive)
    except (zipfile.BadZipFile, OSError) as exc:
        raise InputError(path, f"cannot read as a ZIP archive: {exc}") from exc


def _single_member(path: Path, archive: zipfile.ZipFile) -> zipfile.ZipInfo:
    """:func:`zip_member` of an archive already open."""
    members = [m for m in archive.infolist() if not _zip_metadata(m)]
    if len(members) != 1:
        names = ", ".join(m.filename for m in members[:5]) + (", ..." if len(members) > 5 else "")
        raise InputError(
            path,
            f"a ZIP archive of {len(members)} files ({names or 'none'}); an archive is read"
            " as the one file it holds: unpack it and pass its files or their folder",
        )
    return members[0]


def _zip_metadata(member: zipfile.ZipInfo) -> bool:
    """Whether an archive member is a folder or an archiver's metadata, not a data file."""
    name = member.filename
    base = name.rsplit("/", 1)[-1]
    return member.is_dir() or name.startswith(ZIP_METADATA_PREFIXES) or base.startswith("._")


def _open_zip_member(path: Path) -> BinaryIO:
    """The one file of a ZIP archive (:func:`zip_member`), open for binary reading.

    The archive is opened once; its member's stream keeps the archive's file open until the
    stream is closed. A file that is itself compressed (a ``.csv.gz`` inside the archive) is
    an :class:`InputError` naming it: archives are read one level deep.
    """
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise InputError(path, f"cannot read as a ZIP archive: {exc}") from exc
    try:
        member = _single_member(path, archive)
    except InputError:
        archive.close()
        raise
    try:
        stream = archive.open(member)
        inner = _codec_of(stream.peek(8)[:8])  # peeked, not consumed
    except (zipfile.BadZipFile, OSError, RuntimeError, NotImplementedError) as exc:
        raise InputError(
            path, f"cannot read {member.filename!r} in the ZIP archive: {exc}"
        ) from exc
    if inner is not None:
        stream.close()
        raise InputError(
            path,
            f"{member.filename!r} in the ZIP archive is itself {inner} data: unpack the"
            " archive and pass the file inside",
        )
    return stream  # type: ignore[return-value]


def count_lines(path: Path, block_bytes: int = 16 << 20) -> int:
    """Lines of a (compressed) text file, counted while streaming: bounded memory.

    Used to size an ingest by what a compressed file unpacks to, not by its compressed bytes.
    """
    lines = 0
    last = b"\n"
    try:
        with open_binary(path) as handle:
            while block := handle.read(block_bytes):
                lines += block.count(b"\n")
                last = block[-1:]
    except DECOMPRESSION_ERRORS as exc:
        raise decompression_failed(path, exc) from exc
    return lines + (last != b"\n")


def decompression_failed(path: Path, exc: BaseException) -> InputError:
    """The error to raise when reading ``path`` failed inside its decompressor or file."""
    codec = compression_of(path)
    if codec is not None:
        return InputError(path, f"truncated or corrupt {codec} data: {exc}")
    return InputError(path, f"cannot read: {exc}")
