"""Compressed inputs, recognised by their content (never by the file name alone).

gzip, bzip2, xz, Zstandard and ZIP are told apart by their magic bytes; every reader opens
its file through :func:`open_binary`, so a ``.csv``, an NMEA log or a renamed file is
decompressed the same way. A ZIP archive is read as the one file it holds (as the Danish
Maritime Authority and MarineCadastre publish their daily files, :func:`zip_member`).
Truncated or corrupt compressed data is an :class:`~ais_follow.errors.InputError` naming the
file (see :func:`decompression_failed`).

Text is read as UTF-8 by every reader. A byte-order mark is not data: after decompression, a
UTF-8 mark is skipped, and text marked as UTF-16 (what a spreadsheet's "Unicode text" export
writes) is recoded to UTF-8 as it streams (:func:`text_encoding_of`).
"""

from __future__ import annotations

import codecs
import io
import lzma
import zipfile
import zlib
from pathlib import Path
from typing import Any, BinaryIO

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


BYTE_ORDER_MARKS: tuple[tuple[bytes, str], ...] = (
    (codecs.BOM_UTF8, "utf-8-sig"),
    (codecs.BOM_UTF16_LE, "utf-16-le"),
    (codecs.BOM_UTF16_BE, "utf-16-be"),
)
"""Byte-order marks a text file may start with, and the encoding each one marks."""


def open_binary(path: Path) -> BinaryIO:
    """Open ``path`` for buffered binary reading, decompressed by content, as UTF-8 text bytes.

    Parameters
    ----------
    path
        The file.

    Returns
    -------
    typing.BinaryIO
        A file object with ``read`` and line iteration (pyarrow's decoders for gzip, bzip2
        and Zstandard; Python's :mod:`lzma` for xz, which Arrow has no codec for, and
        :mod:`zipfile` for the one file of a ZIP archive, :func:`zip_member`), past any
        byte-order mark, and recoded from UTF-16 where the mark says so.
    """
    encoding = text_encoding_of(path)
    stream = _decompressed(path)
    if encoding == "utf-8-sig":
        stream.read(len(codecs.BOM_UTF8))
    elif encoding is not None:
        stream = io.BufferedReader(Utf8Recoder(stream, encoding))  # type: ignore[arg-type]
    return stream


def arrow_stream(path: Path) -> pa.NativeFile:
    """Open ``path`` as an Arrow input stream (for pyarrow's CSV reader), decompressed by content.

    Parameters
    ----------
    path
        The file.

    Returns
    -------
    pyarrow.NativeFile
        The stream (Arrow's own decoders; xz through Python's :mod:`lzma`), as
        :func:`open_binary`: past any byte-order mark, UTF-16 recoded to UTF-8.
    """
    encoding = text_encoding_of(path)
    if encoding not in (None, "utf-8-sig"):
        return pa.PythonFile(open_binary(path), mode="r")
    stream = _arrow_decompressed(path)
    if encoding == "utf-8-sig":
        stream.read(len(codecs.BOM_UTF8))
    return stream


def text_encoding_of(path: Path) -> str | None:
    """The encoding the byte-order mark at the start of ``path``'s (decompressed) data names.

    Parameters
    ----------
    path
        The file.

    Returns
    -------
    str or None
        ``"utf-8-sig"``, ``"utf-16-le"``, ``"utf-16-be"`` (:data:`BYTE_ORDER_MARKS`), or
        ``None`` where the data starts with no mark (read as UTF-8).
    """
    try:
        with _decompressed(path) as stream:
            head = stream.read(4)
    except DECOMPRESSION_ERRORS as exc:
        raise decompression_failed(path, exc) from exc
    return next((name for mark, name in BYTE_ORDER_MARKS if head.startswith(mark)), None)


NOT_UTF8_ERRORS = "aisfollow.not_utf8"
"""Decoding error handler that writes a byte sequence invalid in its encoding as ``0xFF``.

``0xFF`` is never valid UTF-8, so the line holding it is a bad line of the readers
(``undecodable bytes (not UTF-8)``), counted and listed as in a UTF-8 file: never a vessel
id or a value with a replacement character in it.
"""
codecs.register_error(NOT_UTF8_ERRORS, lambda error: ("\udcff", error.end))


class Utf8Recoder(io.RawIOBase):
    """A binary stream of UTF-8 bytes recoded from a stream of text in another encoding.

    The other encoding's byte-order mark is dropped. A byte sequence that is not valid in
    it becomes the byte ``0xFF`` (:data:`NOT_UTF8_ERRORS`), so the line that holds it is a
    bad line of the reader, counted and listed; a file cut inside its last character ends
    in one.

    Parameters
    ----------
    raw
        The binary stream, from its first byte.
    encoding
        Its encoding (a name :mod:`codecs` knows, such as ``"utf-16-le"``).
    """

    BLOCK_BYTES = 1 << 20
    """Bytes of ``raw`` decoded at a time."""

    def __init__(self, raw: BinaryIO, encoding: str) -> None:
        super().__init__()
        self._raw = raw
        self._decoder = codecs.getincrementaldecoder(encoding)(errors=NOT_UTF8_ERRORS)
        self._pending = memoryview(b"")
        self._started = False
        self._ended = False

    def readable(self) -> bool:
        """Always True: the stream is read."""
        return True

    def readinto(self, buffer: Any) -> int:
        """Fill ``buffer`` with the next UTF-8 bytes; return how many (0 at the end)."""
        while not self._pending and not self._ended:
            block = self._raw.read(self.BLOCK_BYTES)
            self._ended = not block
            text = self._decoder.decode(block, final=self._ended)
            if not self._started and text:
                text, self._started = text.removeprefix("\ufeff"), True
            self._pending = memoryview(text.encode("utf-8", errors="surrogateescape"))
        size = min(len(buffer), len(self._pending))
        buffer[:size] = self._pending[:size]
        self._pending = self._pending[size:]
        return size

    def close(self) -> None:
        """Close this stream and the one it reads."""
        self._raw.close()
        super().close()


def _decompressed(path: Path) -> BinaryIO:
    """``path`` open for buffered binary reading, decompressed by content (no other step)."""
    codec = compression_of(path)
    if codec == "zip":
        return _open_zip_member(path)
    if codec == "xz":
        try:
            return lzma.open(path, "rb")  # type: ignore[return-value]
        except OSError as exc:
            raise InputError(path, f"cannot open: {exc}") from exc
    return io.BufferedReader(_arrow_decompressed(path))  # type: ignore[arg-type]


def _arrow_decompressed(path: Path) -> pa.NativeFile:
    """``path`` as an Arrow input stream, decompressed by content (no other step)."""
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


SPREADSHEET_HINT = "save its sheet as CSV (UTF-8, or 'Unicode text') and pass that"
"""What to do with a spreadsheet given as an AIS input."""


def _single_member(path: Path, archive: zipfile.ZipFile) -> zipfile.ZipInfo:
    """:func:`zip_member` of an archive already open."""
    names = set(archive.namelist())
    if "xl/workbook.xml" in names:  # an .xlsx is a ZIP archive of XML parts
        raise InputError(path, f"an Excel workbook (.xlsx), not an AIS file: {SPREADSHEET_HINT}")
    if "mimetype" in names and archive.read("mimetype").startswith(b"application/vnd.oasis"):
        raise InputError(path, f"an OpenDocument file (.ods), not an AIS file: {SPREADSHEET_HINT}")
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


def count_lines(path: Path) -> int:
    """Lines of a (compressed) text file, counted while streaming: bounded memory.

    Used to size an ingest by what a compressed file unpacks to, not by its compressed bytes.
    """
    return line_count_and_trailing_blanks(path)[0]


def line_count_and_trailing_blanks(
    path: Path, block_bytes: int = 16 << 20, tail_bytes: int = 1 << 16
) -> tuple[int, int]:
    """Lines of a (compressed) text file and how many of the last are empty, in one pass.

    A last line without its line break counts as a line. Where the last ``tail_bytes``
    hold nothing but line breaks, every line is counted as empty.
    """
    lines, tail = 0, b""
    try:
        with open_binary(path) as handle:
            while block := handle.read(block_bytes):
                lines += block.count(b"\n")
                joined = block if len(block) >= tail_bytes else tail + block
                tail = joined[-tail_bytes:]
    except DECOMPRESSION_ERRORS as exc:
        raise decompression_failed(path, exc) from exc
    if tail and not tail.endswith(b"\n"):
        return lines + 1, 0  # a last line without its line break is a row, not a blank
    body = tail.rstrip(b"\r\n")
    if not body:  # nothing but line breaks (or more of them than the tail holds)
        return lines, lines
    return lines, tail[len(body) :].count(b"\n") - 1  # less the last row's own line break


def decompression_failed(path: Path, exc: BaseException) -> InputError:
    """The error to raise when reading ``path`` failed inside its decompressor or file."""
    codec = compression_of(path)
    if codec is not None:
        return InputError(path, f"truncated or corrupt {codec} data: {exc}")
    return InputError(path, f"cannot read: {exc}")
