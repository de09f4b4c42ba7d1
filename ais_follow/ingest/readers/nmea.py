r"""Raw NMEA AIS (``!AIVDM`` / ``!AIVDO``) reader, decoding with pyais.

Handles what real receiver logs contain:

- multi-fragment messages, assembled by sequence id and channel (fragments that lack a
  predecessor, or groups never completed, are bad lines);
- IEC 61162-450 tag blocks (``\s:rcv,c:1700000000*hh\!AIVDM,...``): ``c`` is the receiver's
  Unix time in seconds (or milliseconds when it has 13 digits);
- a per-line time prefix (``2024-05-01T12:00:00Z !AIVDM,...`` or ``1714564800.5,!AIVDM,...``);
- receiver suffixes after the checksum (``...,0*5C,b003669710,1428621738``: station, Unix time);
- Gatehouse ``$PGHP`` time sentences (they time the next AIS sentence);
- comment lines (``#``), blank lines and other NMEA sentences (skipped and counted) and junk
  (counted and listed as bad lines).

Positions come from types 1/2/3 (Class A), 18 (Class B), 19 (Class B extended, also static), 27
(long range), 4 (base station) and 21 (aid to navigation) and 9 (SAR aircraft); the last three
are marked so that cleaning drops them by reason. Static data comes from types 5, 24 (part A
and part B are separate messages; part B carries type and dimensions), 19, and Inland AIS type 8
DAC 200 FID 10 (length and beam, decoded from decimetres, draught from centimetres).
"""

from __future__ import annotations

import functools
import math
import re
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from pyais.exceptions import InvalidNMEAMessageException, UnknownMessageException
from pyais.messages import AISSentence, NMEASentenceFactory

from ais_follow.errors import InputError
from ais_follow.ingest.alterations import bit
from ais_follow.ingest.readers.base import ReadStats, make_report_frame
from ais_follow.ingest.readers.compression import (
    DECOMPRESSION_ERRORS,
    decompression_failed,
    open_binary,
)
from ais_follow.ingest.schema import (
    KNOT_MS,
    POSITION_FIELDS,
    RECORD_POSITION,
    RECORD_STATIC,
    STATIC_FIELDS,
    STATION_ATON,
    STATION_BASE,
    STATION_MOBILE,
    STATION_SAR_AIRCRAFT,
)

NAT = np.iinfo(np.int64).min
EARLIEST_PLAUSIBLE_S = datetime(1995, 1, 1, tzinfo=UTC).timestamp()
LATEST_PLAUSIBLE_S = datetime(2100, 1, 1, tzinfo=UTC).timestamp()

POSITION_TYPES: dict[int, str] = {
    1: STATION_MOBILE,
    2: STATION_MOBILE,
    3: STATION_MOBILE,
    18: STATION_MOBILE,
    19: STATION_MOBILE,
    27: STATION_MOBILE,
    4: STATION_BASE,
    21: STATION_ATON,
    9: STATION_SAR_AIRCRAFT,
}
STATIC_TYPES = frozenset({5, 19, 24, 8})

Stamp = tuple[float | None, str | None]
"""A record's own time (Unix s, or ``None``) and the name of its source."""


def own_time(
    tag_time: float | None, suffix_time: float | None, prefix_time: float | None
) -> tuple[float | None, str | None]:
    """A line's own time by precedence (tag block, receiver suffix, prefix) and its source name."""
    for time_s, source in ((tag_time, "tag_block"), (suffix_time, "receiver_suffix")):
        if time_s is not None:
            return time_s, source
    return (prefix_time, "prefix") if prefix_time is not None else (None, None)


def _plausible_epoch_s(value: float) -> float | None:
    """Return ``value`` as Unix seconds (milliseconds accepted) if it is a plausible AIS time."""
    if value > 1e11:  # 13-digit millisecond clocks
        value = value / 1000.0
    if EARLIEST_PLAUSIBLE_S <= value <= LATEST_PLAUSIBLE_S:
        return value
    return None


_TRAILING_ZONE_NAME = re.compile(r"\s*\b(UTC|GMT)$", re.IGNORECASE)
"""A time's trailing zone name, read as ``Z``."""


def parse_time_text(text: str) -> float | None:
    """Parse a time prefix or field: Unix seconds/milliseconds or an ISO 8601 time.

    Parameters
    ----------
    text
        The text, e.g. ``"1714564800"``, ``"1714564800.25"``, ``"2024-05-01T12:00:00Z"``,
        ``"2024-05-01 12:00:00,250"`` (a logger's comma before the fraction) or, in square
        brackets as loggers write them, ``"[2024-05-01 12:00:00]"``. An ISO time without an
        offset is taken as UTC, as is one that ends in ``UTC`` or ``GMT``.

    Returns
    -------
    float or None
        Unix time in s, or ``None`` when the text is not a plausible time.
    """
    text = text.strip()
    if text.startswith("[") and text.endswith("]"):
        text = text[1:-1].strip()
    if not text:
        return None
    try:
        return _plausible_epoch_s(float(text))
    except ValueError:
        pass
    text = _TRAILING_ZONE_NAME.sub("Z", text)
    try:
        moment = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return None
    if moment.tzinfo is None:
        moment = moment.replace(tzinfo=UTC)
    return _plausible_epoch_s(moment.timestamp())


def _parse_tag_block(tag: bytes) -> tuple[float | None, bool]:
    """Return (Unix time in s from ``c:``, whether a ``c:`` field was present but implausible)."""
    body = tag.split(b"*", 1)[0]
    for item in body.split(b","):
        if item.startswith(b"c:"):
            try:
                value = _plausible_epoch_s(float(item[2:]))
            except ValueError:
                return None, True
            return value, value is None
    return None, False


def _parse_gatehouse(body: bytes) -> float | None:
    """Return the Unix time of a Gatehouse ``$PGHP,1,yyyy,mm,dd,HH,MM,SS,mmm,...`` sentence.

    The eighth field is milliseconds (0 to 999), as Gatehouse and the DMA AisLib write it.
    """
    fields = body.split(b"*", 1)[0].split(b",")
    if len(fields) < 9 or fields[1] != b"1":
        return None
    try:
        year, month, day, hour, minute, second, milli = (int(f) for f in fields[2:9])
        moment = datetime(year, month, day, hour, minute, second, milli * 1000, tzinfo=UTC)
    except ValueError:
        return None
    return _plausible_epoch_s(moment.timestamp())


def _split_suffix(sentence: bytes) -> tuple[bytes, float | None]:
    """Split receiver fields after the checksum off a sentence; return a Unix time found there."""
    star = sentence.rfind(b"*")
    if star < 0 or len(sentence) <= star + 3:
        return sentence, None
    core, suffix = sentence[: star + 3], sentence[star + 3 :]
    stamp = None
    for item in suffix.split(b","):
        if item and item.replace(b".", b"", 1).isdigit():
            stamp = _plausible_epoch_s(float(item)) or stamp
    return core, stamp


class _Columns:
    """Column-wise accumulator of decoded records, flushed as report-frame chunks."""

    def __init__(self, file_index: int) -> None:
        self.file_index = file_index
        self.reset()

    def reset(self) -> None:
        self.data: dict[str, list[Any]] = {
            name: []
            for name in (
                "vessel_id",
                "time",
                *POSITION_FIELDS,
                *STATIC_FIELDS,
                "station",
                "record",
                "altered",
                "line",
            )
        }

    def __len__(self) -> int:
        return len(self.data["line"])

    def add(self, record: dict[str, Any]) -> None:
        for name, values in self.data.items():
            values.append(record.get(name, math.nan))

    def flush(self) -> pd.DataFrame:
        n_rows = len(self)
        columns: dict[str, Any] = dict(self.data)
        columns["time"] = np.asarray(columns["time"], dtype=np.int64).view("datetime64[ns]")
        columns["station"] = np.asarray(columns["station"], dtype=object)
        columns["record"] = np.asarray(columns["record"], dtype=object)
        columns["altered"] = np.asarray(columns["altered"], dtype=np.uint32)
        columns["file_index"] = np.full(n_rows, self.file_index)
        frame = make_report_frame(columns, n_rows)
        self.reset()
        return frame


def _dims(msg: dict[str, Any]) -> dict[str, float]:
    """Antenna distances in m; A+B == 0 or C+D == 0 means not available (ITU-R M.1371)."""
    out: dict[str, float] = {}
    bow, stern = msg.get("to_bow"), msg.get("to_stern")
    port, starboard = msg.get("to_port"), msg.get("to_starboard")
    if bow is not None and stern is not None and bow + stern > 0:
        out["to_bow_m"], out["to_stern_m"] = float(bow), float(stern)
        out["length_m"] = float(bow + stern)
    if port is not None and starboard is not None and port + starboard > 0:
        out["to_port_m"], out["to_starboard_m"] = float(port), float(starboard)
        out["beam_m"] = float(port + starboard)
    return out


def _code(value: Any) -> float:
    """Integer code of an enum or int; 0 (not available) becomes NaN."""
    number = int(value) if value is not None else 0
    return float(number) if number > 0 else math.nan


def _static_fields(msg: dict[str, Any]) -> dict[str, float] | None:
    """Static vessel fields of a decoded message, or ``None`` if it carries none."""
    msg_type = msg["msg_type"]
    if msg_type == 8:
        if msg.get("dac") != 200 or msg.get("fid") != 10:
            return None
        out: dict[str, float] = {}
        if msg.get("length"):
            out["length_m"] = float(msg["length"])
        if msg.get("beam"):
            out["beam_m"] = float(msg["beam"])
        if msg.get("draught"):
            out["draught_m"] = float(msg["draught"])
        out["eri_ship_type"] = _code(msg.get("shiptype"))
        return out
    if msg_type == 24 and msg.get("partno") != 1:
        return {}  # part A: name only
    out = _dims(msg)
    out["ship_type"] = _code(msg.get("ship_type"))
    if msg_type == 5 and msg.get("draught"):
        out["draught_m"] = float(msg["draught"])
    return out


READ_FIELDS = frozenset(
    [
        "speed",
        "course",
        "heading",
        "to_bow",
        "to_stern",
        "to_port",
        "to_starboard",
        "ship_type",
        "shiptype",
        "draught",
        "partno",
    ]
)
"""The pyais fields read into a record beside its type, MMSI and position: one of them cut by
a short payload becomes missing, and the record is altered (``cut_by_short_payload``)."""


@functools.lru_cache(maxsize=64)
def _fields_past_payload(message_class: type, payload_bits: int) -> tuple[str, ...]:
    """The fields of a pyais message class that do not lie whole in a payload of that length.

    Parameters
    ----------
    message_class
        A pyais message class (its ``fields()`` carry each field's width in bits).
    payload_bits
        Length of the payload, bits (fill bits excluded).

    Returns
    -------
    tuple of str
        Names of the fields that end after the payload. Fields after a variable-length one
        (binary data) have no fixed place and are never listed.
    """
    end = 0
    past: list[str] = []
    for field in message_class.fields():
        if field.metadata.get("variable_length"):
            break
        end += int(field.metadata["width"])
        if end > payload_bits:
            past.append(field.name)
    return tuple(past)


def _truncated_field(msg: dict[str, Any], msg_type: int | None, is_position: bool) -> str | None:
    """The first field a decoded message needs but its payload ended before, or ``None``.

    Every message needs its type (``msg_type``, ``None`` where cut) and MMSI, and a position
    report its longitude and latitude; other fields a short payload lacks are missing values
    like any other.
    """
    if msg_type is None:
        return "msg_type"
    needed = ("mmsi", "lon", "lat") if is_position else ("mmsi",)
    return next((name for name in needed if msg.get(name) is None), None)


def _position_fields(msg: dict[str, Any]) -> dict[str, float]:
    """Position fields in SI units; 'not available' sentinels are kept for cleaning to count."""
    speed = msg.get("speed")
    course = msg.get("course")
    if msg["msg_type"] == 27:  # long range: SOG 63 kn and COG 511 deg are 'not available'
        speed = 102.3 if speed in (None, 63) else speed
        course = 360.0 if course in (None, 511) else course
    heading = msg.get("heading")
    return {
        "lat": float(msg["lat"]),
        "lon": float(msg["lon"]),
        "sog_ms": float(speed) * KNOT_MS if speed is not None else math.nan,
        "cog_deg": float(course) if course is not None else math.nan,
        "heading_deg": float(heading) if heading is not None else math.nan,
    }


class NmeaReader:
    """Read one NMEA file into report-frame chunks.

    Parameters
    ----------
    path
        The file.
    file_index
        Index of the file in this ingest run (kept in every row's source).
    stats
        Statistics object that this reader fills.
    assume_time_s
        Unix time in s given to records without any time information; ``None`` makes a file
        without any time information an error.
    chunk_rows
        Rows per yielded chunk.
    """

    def __init__(
        self,
        path: Path,
        file_index: int,
        stats: ReadStats,
        assume_time_s: float | None = None,
        chunk_rows: int = 200_000,
    ) -> None:
        self.path = path
        self.stats = stats
        self.assume_time_s = assume_time_s
        self.chunk_rows = chunk_rows
        self.columns = _Columns(file_index)
        self.fragments: dict[tuple[Any, str], tuple[list[AISSentence], int, Stamp]] = {}
        self.last_time_s: float | None = None
        self.pending_gatehouse_s: float | None = None
        self.timed_lines = 0

    def __iter__(self) -> Iterator[pd.DataFrame]:
        with open_binary(self.path) as handle:
            lines = enumerate(handle, start=1)
            while True:
                try:
                    line_no, raw = next(lines)
                except StopIteration:
                    break
                except DECOMPRESSION_ERRORS as exc:
                    raise decompression_failed(self.path, exc) from exc
                self.stats.lines += 1
                self._line(line_no, raw)
                if len(self.columns) >= self.chunk_rows:
                    yield self.columns.flush()
        for sentences, first_line, _ in self.fragments.values():
            self.stats.bad(first_line, "incomplete multi-fragment message", sentences[0].raw)
        self.fragments.clear()
        if self.timed_lines == 0 and self.assume_time_s is None and self.stats.records > 0:
            raise InputError(
                self.path,
                "no time information in the file (no tag block 'c:' field, time prefix, "
                "receiver time suffix or $PGHP sentence); pass --assume-time ISO to give one",
            )
        if len(self.columns):
            yield self.columns.flush()

    def _line(self, line_no: int, raw: bytes) -> None:
        line = raw.strip()
        if not line:
            self.stats.skipped["blank"] += 1
            return
        if line.startswith(b"#"):
            self.stats.skipped["comment"] += 1
            return
        starts = [i for i in (line.find(b"\\"), line.find(b"!"), line.find(b"$")) if i >= 0]
        if not starts:
            self.stats.bad(line_no, "not an NMEA sentence", line)
            return
        start = min(starts)
        prefix_time = parse_time_text(line[:start].decode("ascii", "replace").strip(" ,;|\t"))
        if start > 0 and prefix_time is None:
            self.stats.bad(line_no, "unreadable text before the sentence", line)
            return
        body = line[start:]
        tag_time = None
        if body.startswith(b"\\"):
            end = body.find(b"\\", 1)
            if end < 0:
                self.stats.bad(line_no, "unterminated tag block", line)
                return
            tag_time, implausible = _parse_tag_block(body[1:end])
            if implausible:
                self.stats.bad(line_no, "implausible tag block time 'c:'", line)
                return
            body = body[end + 1 :]
        if body.startswith(b"$"):
            self._other_sentence(body)
            return
        body, suffix_time = _split_suffix(body)
        line_time, source = own_time(tag_time, suffix_time, prefix_time)
        if body[3:6] not in (b"VDM", b"VDO"):
            self.stats.skipped["other_nmea_sentence"] += 1
            return
        self._ais_sentence(line_no, line, body, line_time, source)

    def _other_sentence(self, body: bytes) -> None:
        if body.startswith(b"$PGHP"):
            self.pending_gatehouse_s = _parse_gatehouse(body)
            self.stats.skipped["gatehouse_time_sentence"] += 1
        else:
            self.stats.skipped["other_nmea_sentence"] += 1

    def _ais_sentence(
        self,
        line_no: int,
        line: bytes,
        body: bytes,
        line_time: float | None,
        source: str | None,
    ) -> None:
        if line_time is None and self.pending_gatehouse_s is not None:
            line_time, source = self.pending_gatehouse_s, "gatehouse_pghp"
        self.pending_gatehouse_s = None
        try:
            sentence = NMEASentenceFactory.produce(body)
        except (InvalidNMEAMessageException, UnknownMessageException, ValueError) as exc:
            self.stats.bad(line_no, f"malformed AIS sentence ({exc.__class__.__name__})", line)
            return
        if not isinstance(sentence, AISSentence):
            self.stats.skipped["other_nmea_sentence"] += 1
            return
        if not sentence.is_valid:
            self.stats.bad(line_no, "checksum mismatch", line)
            return
        if not sentence.payload:
            self.stats.bad(line_no, "empty AIS payload", line)
            return
        if sentence.frag_cnt == 1:
            self._decode([sentence], line_no, (line_time, source), line)
            return
        key = (sentence.seq_id, sentence.channel)
        if sentence.frag_num == 1:
            if key in self.fragments:
                old, old_line, _ = self.fragments.pop(key)
                self.stats.bad(old_line, "incomplete multi-fragment message", old[0].raw)
            self.fragments[key] = ([sentence], line_no, (line_time, source))
            return
        group = self.fragments.get(key)
        if group is None or len(group[0]) != sentence.frag_num - 1:
            self.stats.bad(line_no, "fragment without its preceding fragments", line)
            return
        group[0].append(sentence)
        if len(group[0]) == sentence.frag_cnt:
            del self.fragments[key]
            first = group[2] if group[2][0] is not None else (line_time, source)
            self._decode(group[0], group[1], first, line)

    def _resolve_time(self, stamp: Stamp) -> tuple[float | None, int]:
        """Time of a record and its alteration flag (0, or a time taken from elsewhere).

        Every record's time source is counted in the file's ``time_sources``.
        """
        line_time, source = stamp
        if line_time is not None:
            self.timed_lines += 1
            self.last_time_s = line_time
            self.stats.time_sources[source or "line"] += 1
            return line_time, 0
        if self.last_time_s is not None:
            self.stats.time_sources["previous_line"] += 1
            return self.last_time_s, int(bit("time_from_previous_line"))
        if self.assume_time_s is not None:
            self.stats.time_sources["assumed"] += 1
            return self.assume_time_s, int(bit("time_assumed"))
        self.stats.time_sources["none"] += 1
        return None, 0

    def _decode(
        self,
        sentences: list[AISSentence],
        line_no: int,
        stamp: Stamp,
        line: bytes,
    ) -> None:
        try:
            sentence = AISSentence.assemble_from_iterable(sentences)
            decoded = sentence.decode()
            msg = decoded.asdict()
        except Exception as exc:  # pyais raises many kinds on truncated payloads
            self.stats.bad(line_no, f"undecodable AIS payload ({exc.__class__.__name__})", line)
            return
        # pyais reads a field cut by a short payload from the bits there are: a wrong value
        cut = _fields_past_payload(type(decoded), len(sentence.bv))
        for name in cut:
            msg[name] = None
        msg_type = None if msg.get("msg_type") is None else int(msg["msg_type"])
        is_position = msg_type in POSITION_TYPES
        short = _truncated_field(msg, msg_type, is_position)
        if short is not None:  # without its whole type, MMSI or position it is no record
            problem = f"AIS payload too short for its message type (no {short})"
            self.stats.bad(line_no, problem, line)
            return
        self.stats.messages[f"type_{msg_type}"] += 1
        static = _static_fields(msg) if msg_type in STATIC_TYPES else None
        if not is_position and static is None:
            self.stats.skipped["message_type_not_used"] += 1
            return
        if not is_position and not static:
            self.stats.skipped["static_message_without_vessel_data"] += 1  # e.g. 24 part A
            return
        time_s, flags = self._resolve_time(stamp)
        base = {
            "vessel_id": str(msg["mmsi"]),
            "time": NAT if time_s is None else round(time_s * 1e9),
            "line": line_no,
            "altered": (flags if is_position else 0)
            | (bit("cut_by_short_payload") if READ_FIELDS.intersection(cut) else 0),
        }
        if is_position:
            record = {**base, **_position_fields(msg), **(static or {})}
            record["station"] = POSITION_TYPES[msg_type]
            record["record"] = RECORD_POSITION
            self.stats.records += 1
            self.columns.add(record)
        else:
            record = {**base, **static, "station": STATION_MOBILE, "record": RECORD_STATIC}
            self.stats.static_records += 1
            self.columns.add(record)
