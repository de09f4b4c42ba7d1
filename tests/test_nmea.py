import functools
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ais_follow.errors import InputError
from ais_follow.ingest.alterations import count_alterations
from ais_follow.ingest.config import IngestOptions
from ais_follow.ingest.job import ingest
from ais_follow.ingest.readers import ReadStats, read_file
from ais_follow.ingest.readers.nmea import parse_time_text
from ais_follow.ingest.schema import KNOT_MS
from tests.conftest import position_sentences, tag

T0 = pd.Timestamp("2024-05-01T08:00:00Z").timestamp()


def read_all(path: Path, **kwargs) -> tuple[pd.DataFrame, ReadStats]:
    stats = ReadStats(str(path), "nmea")
    frames = list(read_file(path, file_index=0, stats=stats, **kwargs))
    return (pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()), stats


def test_gpsd_position_vectors_decode(real_ais: Path, tmp_path: Path) -> None:
    vectors = json.loads((real_ais / "gpsd_static_vectors.json").read_text())["vectors"]
    positions = [v for v in vectors if v["expect"] and "sog_kn" in v["expect"]]
    assert len(positions) >= 3
    for vector in positions:
        path = tmp_path / "pos.nmea"
        path.write_text("\n".join(tag(s, T0) for s in vector["sentences"]) + "\n")
        frame, stats = read_all(path)
        assert stats.bad_line_count == 0
        row = frame.iloc[0]
        expect = vector["expect"]
        assert row["vessel_id"] == str(expect["mmsi"])
        assert row["sog_ms"] == pytest.approx(expect["sog_kn"] * KNOT_MS, abs=1e-9)
        assert row["lat"] == pytest.approx(expect["lat"], abs=1e-5)
        assert row["lon"] == pytest.approx(expect["lon"], abs=1e-5)
        assert row["cog_deg"] == pytest.approx(expect["cog"], abs=1e-6)
        assert row["heading_deg"] == expect["heading"]  # raw; cleaning turns 511 into NaN


def _static_join_file(tmp_path: Path, vector: dict) -> Path:
    """Static sentences at T0, then a position report of the same MMSI 10 s later."""
    mmsi = vector["expect"]["mmsi"]
    lines = []
    for sentence in vector["sentences"]:
        first_fragment = ",1,1," in sentence or ",2,1," in sentence
        lines.append(tag(sentence, T0) if first_fragment else sentence)
    lines += [tag(s, T0 + 10) for s in position_sentences(mmsi, 50.0, 7.6)]
    path = tmp_path / f"static_{mmsi}.nmea"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("index", [0, 1, 2])
def test_gpsd_static_vectors_join_to_positions(real_ais: Path, tmp_path: Path, index: int) -> None:
    vector = json.loads((real_ais / "gpsd_static_vectors.json").read_text())["vectors"][index]
    expect = vector["expect"]
    path = _static_join_file(tmp_path, vector)
    report = ingest([path], tmp_path / "t.parquet")
    tracks = pd.read_parquet(tmp_path / "t.parquet")
    assert report.rows_out == 1
    row = tracks.iloc[0]
    assert row["vessel_id"] == str(expect["mmsi"])
    for key in ("to_bow", "to_stern", "to_port", "to_starboard"):
        if key in expect:
            assert row[f"{key}_m"] == expect[key], key
    if "to_bow" in expect:
        assert row["length_m"] == expect["to_bow"] + expect["to_stern"]
    if "ship_type" in expect:
        assert row["ship_type"] == expect["ship_type"]
    if "draught_m" in expect:
        assert row["draught_m"] == pytest.approx(expect["draught_m"])
    if "length_dm" in expect:
        assert row["length_m"] == pytest.approx(expect["length_dm"] / 10)
        assert row["beam_m"] == pytest.approx(expect["beam_dm"] / 10)
        assert row["draught_m"] == pytest.approx(expect["draught_cm"] / 100)
        assert row["eri_ship_type"] == expect["eri_ship_type"]


def test_gpsd_orphan_fragment_yields_nothing(real_ais: Path, tmp_path: Path) -> None:
    vector = json.loads((real_ais / "gpsd_static_vectors.json").read_text())["vectors"][-1]
    assert vector["expect"] is None
    path = tmp_path / "orphan.nmea"
    lines = [tag(s, T0) for s in position_sentences(211000001, 50.0, 7.6)] + vector["sentences"]
    path.write_text("\n".join(lines) + "\n")
    frame, stats = read_all(path)
    assert len(frame) == 1
    assert stats.bad_line_count == 1


def test_real_dispatcher_sample_counts_add_up(real_ais: Path, tmp_path: Path) -> None:
    path = real_ais / "pyais_nmea_data_sample.txt"
    report = ingest(
        [path],
        tmp_path / "t.parquet",
        report_path=tmp_path / "r.json",
        options=IngestOptions(assume_time=pd.Timestamp("2024-01-01T00:00:00Z")),
    )
    saved = json.loads((tmp_path / "r.json").read_text())
    assert saved["rows_in"] == saved["rows_out"] + sum(saved["dropped"].values())
    assert saved["rows_out"] == len(pd.read_parquet(tmp_path / "t.parquet"))
    assert report.rows_in > 700
    assert saved["dropped"]["base_station"] > 0  # type 4 messages are in that feed
    assert saved["bad_lines"]["by_problem"]["empty AIS payload"] > 0
    lines = sum(1 for _ in path.open("rb"))
    entry = saved["inputs"][0]
    accounted = entry["records"] + entry["static_records"] + entry["bad_lines"]
    accounted += sum(entry["skipped"].values())
    # every line is a record, a static record, a skipped line, a bad line, or one more
    # fragment of a multi-fragment message
    assert accounted <= lines
    assert lines - accounted == sum(1 for line in path.open() if ",2,2," in line)


def test_mixed_file_gatehouse_times_and_skips(real_ais: Path) -> None:
    frame, stats = read_all(real_ais / "pyais_timestamped.ais")
    assert stats.skipped["gatehouse_time_sentence"] == 4
    assert len(frame) == 4
    years = sorted(frame["time"].dt.year)
    assert years == [2008, 2008, 2009, 2009]  # each record timed by the $PGHP before it


def test_tag_block_groups_assemble_multi_fragment(real_ais: Path) -> None:
    frame, stats = read_all(real_ais / "pyais_sample.ais")
    statics = frame[frame["record"] == "static"]
    assert len(statics) == 1  # the !SAVDM 2-fragment type 5 split over two tag-block lines
    assert statics["time"].iloc[0] == pd.Timestamp(1428621738, unit="s", tz="UTC")
    assert stats.bad_line_problems["not an NMEA sentence"] == 1


def test_file_without_time_is_an_error_unless_assumed(real_ais: Path) -> None:
    with pytest.raises(InputError, match="no time information"):
        read_all(real_ais / "pyais_messages.ais")
    frame, stats = read_all(real_ais / "pyais_messages.ais", assume_time_s=T0)
    assert len(frame) == 6
    assert count_alterations(frame["altered"].to_numpy())["time_assumed"] == 6
    assert stats.time_sources["assumed"] == 6


def test_time_prefix_and_receiver_suffix(tmp_path: Path) -> None:
    sentence = position_sentences(211000001, 50.0, 7.6)[0]
    path = tmp_path / "times.nmea"
    path.write_text(
        f"2024-05-01T08:00:05Z {sentence}\n"
        f"1714550410.5,{sentence}\n"
        f"{sentence},b003669710,1714550420\n"
        f"[2024-05-01 08:00:25] {sentence}\n"  # as loggers write it
        f"2024-05-01 08:00:30,250 | {sentence}\n"  # Python logging's comma
        f"2024-05-01 08:00:35 UTC;{sentence}\n"
        f"[2024-05-01 08:00:40 {sentence}\n"  # not a time: a bad line, not a guess
    )
    frame, stats = read_all(path)
    assert stats.bad_line_count == 1
    assert stats.bad_lines[0].line == 7
    seconds = (frame["time"] - pd.Timestamp("2024-05-01T08:00:00Z")).dt.total_seconds()
    np.testing.assert_allclose(seconds, [5.0, 10.5, 20.0, 25.0, 30.25, 35.0], atol=1e-6)


def test_lines_without_time_inherit_the_previous_time(tmp_path: Path) -> None:
    first, second = (position_sentences(211000001, 50.0 + i / 100, 7.6)[0] for i in range(2))
    path = tmp_path / "inherit.nmea"
    path.write_text(tag(first, T0) + "\n" + second + "\n")
    frame, stats = read_all(path)
    assert list(frame["time"]) == [pd.Timestamp(T0, unit="s", tz="UTC")] * 2
    assert count_alterations(frame["altered"].to_numpy())["time_from_previous_line"] == 1
    assert stats.time_sources == {"tag_block": 1, "previous_line": 1}


def test_junk_checksum_and_incomplete_messages_are_bad_lines(tmp_path: Path) -> None:
    good = tag(position_sentences(211000001, 50.0, 7.6)[0], T0)
    broken = good[:-2] + ("00" if not good.endswith("00") else "11")
    path = tmp_path / "bad.nmea"
    path.write_text(
        "\n".join(
            [
                "# a comment",
                "",
                good,
                "hello world",
                broken,
                "!AIVDM,2,1,1,A,55?MbV02;H;s<HtKR20EHE:0@T4@Dn2222222216L961O5Gf0NSQEp6ClRp8,0*1C",
                "$GPGGA,184353.07,1929.045,S,02410.506,E,1,04,2.6,100.00,M,-33.9,M,,0000*6D",
            ]
        )
        + "\n"
    )
    frame, stats = read_all(path)
    assert len(frame) == 1
    assert stats.skipped["comment"] == 1
    assert stats.skipped["blank"] == 1
    assert stats.skipped["other_nmea_sentence"] == 1
    assert stats.bad_line_problems == {
        "not an NMEA sentence": 1,
        "checksum mismatch": 1,
        "incomplete multi-fragment message": 1,
    }
    assert {b.line for b in stats.bad_lines} == {4, 5, 6}


def _cut_payload(sentence: str, characters: int, fill_bits: int = 0) -> str:
    """``sentence`` with its payload cut to ``characters`` and a valid checksum.

    The cut payload holds ``6 * characters - fill_bits`` bits.
    """
    fields = sentence[1 : sentence.index("*")].split(",")
    body = ",".join([*fields[:5], fields[5][:characters], str(fill_bits)])
    checksum = functools.reduce(lambda a, b: a ^ ord(b), body, 0)
    return f"!{body}*{checksum:02X}"


def test_a_short_payload_is_a_bad_line_or_its_cut_fields_missing(tmp_path: Path) -> None:
    full = position_sentences(211000001, 50.0, 7.6, sog_kn=8.0)[0]
    assert len(full.split(",")[5]) == 28  # 168 bits: type 1 whole
    lines = [
        tag(full, T0),
        tag(_cut_payload(full, 12), T0 + 10),  # 72 bits: lon (bits 61 to 88) cut
        tag(_cut_payload(full, 6), T0 + 20),  # 36 bits: the MMSI (bits 8 to 37) cut
        tag(_cut_payload(full, 20), T0 + 30),  # 120 bits: lat ends at 115, course at 127
        tag(_cut_payload(full, 1, fill_bits=5), T0 + 40),  # 1 bit: not even the type
    ]
    path = tmp_path / "short.nmea"
    path.write_text("\n".join(lines) + "\n")
    frame, stats = read_all(path)
    # pyais reads a cut field from the bits there are (lon 3e-05 here): never a position
    assert stats.bad_line_problems == {
        "AIS payload too short for its message type (no lon)": 1,
        "AIS payload too short for its message type (no mmsi)": 1,
        "AIS payload too short for its message type (no msg_type)": 1,
    }
    assert {b.line for b in stats.bad_lines} == {2, 3, 5}
    assert len(frame) == 2
    assert frame["lat"].tolist() == pytest.approx([50.0, 50.0], abs=1e-5)
    assert frame["lon"].tolist() == pytest.approx([7.6, 7.6], abs=1e-5)
    assert frame["sog_ms"].tolist() == pytest.approx([8.0 * KNOT_MS] * 2)
    assert frame["cog_deg"].iloc[0] == pytest.approx(90.0)
    assert math.isnan(frame["cog_deg"].iloc[1])  # cut: missing, not the bits read
    assert math.isnan(frame["heading_deg"].iloc[1])
    assert count_alterations(frame["altered"].to_numpy()) == {"cut_by_short_payload": 1}
    assert count_alterations(frame["altered"].to_numpy()[1:]) == {"cut_by_short_payload": 1}


def test_a_static_report_cut_short_keeps_its_whole_fields_and_is_counted_altered(
    tmp_path: Path,
) -> None:
    from pyais.encode import encode_dict

    static = {"type": 5, "mmsi": 211000001, "to_bow": 80, "to_stern": 30, "to_port": 5}
    static |= {"to_starboard": 6, "ship_type": 79, "draught": 2.8}
    full = encode_dict(static, talker_id="AI", sentence_type="VDM")
    payload = "".join(s.split(",")[5] for s in full)
    assert len(payload) == 71  # 424 bits less 2 fill bits
    assert len(full) == 2
    # the first fragment alone, as one sentence cut to 50 characters (300 bits): the
    # dimensions (bits 240 to 269) whole, the draught (bits 294 to 301) cut inside, where
    # pyais reads 0.7 m from the 6 bits there are
    cut = _cut_payload(full[0].replace(",2,1,", ",1,1,", 1), 50)
    lines = [tag(cut, T0), *(tag(s, T0 + 10) for s in position_sentences(211000001, 50.0, 7.6))]
    path = tmp_path / "static.nmea"
    path.write_text("\n".join(lines) + "\n")
    report = ingest([path], tmp_path / "tracks.parquet")
    assert report.altered.get("cut_by_short_payload") == 1
    tracks = pd.read_parquet(tmp_path / "tracks.parquet")
    assert tracks["length_m"].tolist() == [110.0]
    assert tracks["beam_m"].tolist() == [11.0]
    assert tracks["draught_m"].isna().all()  # cut: missing, not 0.7 m


def test_mostly_bad_file_is_an_error_and_writes_nothing(tmp_path: Path) -> None:
    path = tmp_path / "junk.nmea"
    good = tag(position_sentences(211000001, 50.0, 7.6)[0], T0)
    path.write_text(good + "\n" + "\n".join(f"!AIVDM,noise{i}" for i in range(10)) + "\n")
    with pytest.raises(InputError, match=r"junk.nmea, line 2: 10 of 11 lines are bad"):
        ingest([path], tmp_path / "out.parquet")
    assert not (tmp_path / "out.parquet").exists()
    assert list(tmp_path.iterdir()) == [path]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("1714550400", 1714550400.0),
        ("1714550400123", 1714550400.123),
        ("2024-05-01T08:00:00Z", 1714550400.0),
        ("2024-05-01 08:00:00", 1714550400.0),
        ("12", None),
        ("yesterday", None),
        ("", None),
    ],
)
def test_parse_time_text(text: str, expected: float | None) -> None:
    got = parse_time_text(text)
    if expected is None:
        assert got is None
    else:
        assert math.isclose(got, expected)
