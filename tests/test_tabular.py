import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ais_follow.errors import ConfigError, InputError
from ais_follow.ingest.job import ingest
from ais_follow.ingest.readers import ReadStats, detect_format, load_column_map, read_file
from ais_follow.ingest.readers.tabular import CSV_MODES
from ais_follow.ingest.schema import KNOT_MS, TRACK_COLUMN_NAMES

DMA_HEADER = (
    "# Timestamp,Type of mobile,MMSI,Latitude,Longitude,Navigational status,ROT,SOG,COG,"
    "Heading,IMO,Callsign,Name,Ship type,Cargo type,Width,Length,"
    "Type of position fixing device,Draught,Destination,ETA,Data source type,A,B,C,D"
)


def dma_row(
    stamp: str, mmsi: str, lat: float, lon: float, sog: str = "8.0", mobile: str = "Class A"
) -> str:
    return (
        f"{stamp},{mobile},{mmsi},{lat},{lon},Under way using engine,0.0,{sog},90.0,511,"
        f"Unknown,CALL,NAME,Cargo,,11.4,110,GPS,2.8,KOBLENZ,,AIS,80,30,6,5"
    )


def read_all(path: Path, fmt: str = "auto", **kwargs) -> tuple[pd.DataFrame, ReadStats]:
    stats = ReadStats(str(path), fmt)
    frames = list(read_file(path, file_index=0, stats=stats, **kwargs))
    return pd.concat(frames, ignore_index=True), stats


def test_dma_csv_reads_units_and_static(tmp_path: Path) -> None:
    path = tmp_path / "aisdk.csv"
    path.write_text(
        DMA_HEADER
        + "\n"
        + dma_row("01/05/2024 08:00:00", "219000001", 55.5, 10.5)
        + "\n"
        + dma_row("01/05/2024 08:00:10", "2190047", 55.6, 10.6, sog="", mobile="Base Station")
        + "\n"
    )
    assert detect_format(path) == "dma"
    frame, stats = read_all(path)
    assert stats.format == "dma"
    first = frame.iloc[0]
    assert first["time"] == pd.Timestamp("2024-05-01T08:00:00Z")  # day first
    assert first["sog_ms"] == pytest.approx(8.0 * KNOT_MS)
    assert (first["to_bow_m"], first["to_stern_m"], first["beam_m"]) == (80, 30, 11.4)
    assert first["ship_type"] == 70
    assert list(frame["station"]) == ["mobile", "base_station"]
    assert list(frame["line"]) == [2, 3]


def test_marinecadastre_csv(tmp_path: Path) -> None:
    path = tmp_path / "AIS_2023_01_01.csv"
    path.write_text(
        "MMSI,BaseDateTime,LAT,LON,SOG,COG,Heading,VesselName,IMO,CallSign,VesselType,Status,"
        "Length,Width,Draft,Cargo,TransceiverClass\n"
        "367000001,2023-01-01T00:00:01,29.9,-90.1,5.0,180.0,179,TUG,IMO1,WDA,31,0,30,10,3.5,,A\n"
    )
    assert detect_format(path) == "marinecadastre"
    frame, _ = read_all(path)
    row = frame.iloc[0]
    assert row["time"] == pd.Timestamp("2023-01-01T00:00:01Z")
    assert row["sog_ms"] == pytest.approx(5.0 * KNOT_MS)
    assert (row["length_m"], row["beam_m"], row["draught_m"], row["ship_type"]) == (30, 10, 3.5, 31)


def test_column_map_csv_with_unix_times_and_ms(tmp_path: Path) -> None:
    mapping = tmp_path / "map.toml"
    mapping.write_text(
        '[columns]\nvessel_id = "ship"\ntime = "ts"\nlat = "y"\nlon = "x"\nsog = "v"\n'
        '[units]\nsog = "m/s"\ntime = "unix_s"\n'
    )
    path = tmp_path / "custom.csv"
    path.write_text(
        "ship,ts,y,x,v\nanon-7,1714550400,50.0,7.6,3.5\nanon-7,1714550410,50.001,7.6,3.6\n"
    )
    assert detect_format(path) == "csv"
    frame, _ = read_all(path, column_map=load_column_map(mapping))
    assert list(frame["vessel_id"]) == ["anon-7", "anon-7"]  # any id, not only MMSIs
    assert list(frame["sog_ms"]) == [3.5, 3.6]
    assert frame["time"].iloc[1] == pd.Timestamp("2024-05-01T08:00:10Z")


def test_iso_times_with_offsets_become_utc(tmp_path: Path) -> None:
    path = tmp_path / "canon.csv"
    path.write_text(
        "vessel_id,time,lat,lon\nv1,2024-05-01T10:00:00+02:00,50,7\nv1,2024-05-01T08:00:10Z,50,7\n"
    )
    frame, _ = read_all(path)
    assert list(frame["time"]) == [
        pd.Timestamp("2024-05-01T08:00:00Z"),
        pd.Timestamp("2024-05-01T08:00:10Z"),
    ]


def test_tracks_parquet_reads_back_identically(tmp_path: Path) -> None:
    path = tmp_path / "aisdk.csv"
    rows = [
        dma_row(f"01/05/2024 08:00:{s:02d}", "219000001", 55.5 + s / 1e4, 10.5)
        for s in range(0, 60, 10)
    ]
    path.write_text(DMA_HEADER + "\n" + "\n".join(rows) + "\n")
    ingest([path], tmp_path / "a.parquet")
    ingest([tmp_path / "a.parquet"], tmp_path / "b.parquet")
    first, second = pd.read_parquet(tmp_path / "a.parquet"), pd.read_parquet(tmp_path / "b.parquet")
    assert list(first.columns) == list(TRACK_COLUMN_NAMES)
    value_columns = [c for c in TRACK_COLUMN_NAMES if c != "source"]
    pd.testing.assert_frame_equal(first[value_columns], second[value_columns])
    assert second["source"].iloc[0].endswith("a.parquet:1")


def test_missing_required_column_is_named(tmp_path: Path) -> None:
    path = tmp_path / "partial.csv"
    path.write_text("vessel_id,time,lat\nv1,2024-05-01T08:00:00Z,50\n")
    with pytest.raises(
        InputError, match=r"partial.csv: missing required column\(s\) 'lon' \(lon\)"
    ):
        read_all(path)


def test_short_row_and_unparseable_value_are_listed_with_lines(tmp_path: Path) -> None:
    path = tmp_path / "dirty.csv"
    lines = [dma_row(f"01/05/2024 08:00:{s:02d}", "219000001", 55.5, 10.5) for s in range(10)]
    lines[3] = "01/05/2024 08:00:03,Class A,219000001"
    lines[6] = dma_row("01/05/2024 08:00:06", "219000001", 55.5, 10.5, sog="fast")
    path.write_text(DMA_HEADER + "\n" + "\n".join(lines) + "\n")
    report = ingest([path], tmp_path / "t.parquet")
    assert report.rows_in == 8
    # the fast read gave up and the file was read again: counted once, not twice
    assert (report.inputs[0]["records"], report.inputs[0]["lines"]) == (8, 10)
    listed = {(b["line"], b["problem"]) for b in report.bad_lines["first"]}
    assert listed == {(5, "expected 26 fields, found 3"), (8, "unparseable number in column 'SOG'")}
    tracks = pd.read_parquet(tmp_path / "t.parquet")
    assert sorted(int(s.rsplit(":", 1)[1]) for s in tracks["source"]) == [2, 3, 4, 6, 7, 9, 10, 11]


def test_unknown_format_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "notes.txt"
    path.write_text("just some words\nand more\n")
    with pytest.raises(InputError, match=r"notes\.txt: unknown format"):
        detect_format(path)
    with pytest.raises(InputError, match=r"nope\.csv: no such file"):
        detect_format(tmp_path / "nope.csv")
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(InputError, match="empty file"):
        detect_format(empty)


def test_corrupt_parquet_is_a_clear_error(tmp_path: Path) -> None:
    path = tmp_path / "broken.parquet"
    path.write_bytes(b"PAR1" + np.random.default_rng(0).bytes(100))
    with pytest.raises(InputError, match=r"broken\.parquet: cannot read as Parquet"):
        read_all(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[columns]\nvessel_id = "a"\n', r"required column\(s\) \['time', 'lat', 'lon'\]"),
        ('[columns]\nvessel_id="a"\ntime="b"\nlat="c"\nlon="d"\nspeed="e"\n', "unknown canonical"),
        ('[columns]\nvessel_id="a"\ntime="b"\nlat="c"\nlon="d"\n[units]\nsog="mph"\n', "mph"),
        ("[columns\n", "not valid TOML"),
        ('[cols]\nvessel_id = "a"\n', r"unknown table\(s\) \['cols'\]"),
    ],
)
def test_bad_column_maps(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "map.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_column_map(path)


def test_streamed_csv_with_a_late_broken_row_is_reread_exactly(tmp_path: Path, monkeypatch) -> None:
    from ais_follow.ingest.readers import tabular

    path = tmp_path / "big.csv"
    lines = [
        dma_row(f"01/05/2024 08:{s // 60:02d}:{s % 60:02d}", "219000001", 55.5 + s * 2e-5, 10.5)
        for s in range(0, 3000, 10)
    ]
    lines[250] = "01/05/2024 08:41:40,Class A"
    path.write_text(DMA_HEADER + "\n" + "\n".join(lines) + "\n")
    expected = ingest([path], tmp_path / "whole.parquet")
    monkeypatch.setattr(tabular, "WHOLE_FILE_BYTES", 0)  # force streaming
    monkeypatch.setattr(tabular, "CSV_BLOCK_BYTES", 4096)  # many blocks: chunks yielded first
    streamed = ingest([path], tmp_path / "streamed.parquet")
    assert streamed.rows_in == expected.rows_in == 299
    assert streamed.bad_lines["first"] == expected.bad_lines["first"]
    assert streamed.bad_lines["first"][0]["line"] == 252
    pd.testing.assert_frame_equal(
        pd.read_parquet(tmp_path / "whole.parquet").drop(columns="source"),
        pd.read_parquet(tmp_path / "streamed.parquet").drop(columns="source"),
    )


AISHUB_HEADER = (
    "MMSI,TIME,LONGITUDE,LATITUDE,COG,SOG,HEADING,ROT,NAVSTAT,IMO,NAME,CALLSIGN,TYPE,"
    "A,B,C,D,DRAUGHT,DEST,ETA"
)


def test_an_aishub_export_is_read_by_its_column_names(tmp_path: Path) -> None:
    path = tmp_path / "aishub.csv"
    path.write_text(
        AISHUB_HEADER
        + "\n211000001,2024-06-03 09:00:00 GMT,7.6,50.1,10.5,8.0,11,0,0,0,SHIP,CALL,70,"
        + "80,30,6,5,2.5,KOBLENZ,0\n211000001,2024-06-03 09:00:10 GMT,7.6001,50.1003,10.5,8.2,"
        + "11,0,0,0,SHIP,CALL,70,80,30,6,5,2.5,KOBLENZ,0\n"
    )
    assert detect_format(path) == "csv"
    frame, stats = read_all(path)
    assert list(frame["time"]) == [
        pd.Timestamp("2024-06-03T09:00:00Z"),
        pd.Timestamp("2024-06-03T09:00:10Z"),
    ]
    np.testing.assert_allclose(frame["sog_ms"], [8.0 * KNOT_MS, 8.2 * KNOT_MS])  # knots
    np.testing.assert_allclose(frame["lat"], [50.1, 50.1003])
    np.testing.assert_allclose(frame["lon"], [7.6, 7.6001])
    first = frame.iloc[0]
    assert (first["to_bow_m"], first["to_stern_m"], first["to_port_m"]) == (80, 30, 6)
    assert (first["heading_deg"], first["cog_deg"], first["draught_m"]) == (11, 10.5, 2.5)
    assert stats.bad_line_count == 0
    # the report says what each canonical field was read from
    assert stats.as_dict()["columns"] == {
        "vessel_id": "MMSI",
        "time": "TIME",
        "lat": "LATITUDE",
        "lon": "LONGITUDE",
        "sog": "SOG",
        "cog_deg": "COG",
        "heading_deg": "HEADING",
        "draught_m": "DRAUGHT",
        "to_bow_m": "A",
        "to_stern_m": "B",
        "to_port_m": "C",
        "to_starboard_m": "D",
    }


def test_plain_exports_map_by_name_in_csv_and_parquet(tmp_path: Path) -> None:
    csv_path = tmp_path / "plain.csv"
    csv_path.write_text(
        "mmsi,timestamp,lat,lon,sog,cog\n"
        "211000002,2024-06-03T09:00:00,50.1,7.6,5.0,90\n"
        "211000002,2024-06-03T09:00:10+00:00,50.1,7.6005,5.0,90\n"
    )
    assert detect_format(csv_path) == "csv"  # not taken for MarineCadastre's classic layout
    from_csv, _ = read_all(csv_path)
    table = pd.DataFrame(
        {
            "Vessel_ID": ["a", "a"],
            "DateTime": pd.to_datetime(["2024-06-03T09:00:00", "2024-06-03T09:00:10"], utc=True),
            "Latitude": [50.1, 50.1],
            "Longitude": [7.6, 7.6005],
            "speed": [5.0, 5.0],
        }
    )
    parquet_path = tmp_path / "plain.parquet"
    table.to_parquet(parquet_path)
    from_parquet, stats = read_all(parquet_path)
    assert stats.columns["time"] == "DateTime"
    for frame in (from_csv, from_parquet):
        assert list(frame["time"]) == list(table["DateTime"])
        np.testing.assert_allclose(frame["sog_ms"], 5.0 * KNOT_MS)
        np.testing.assert_allclose(frame["lon"], [7.6, 7.6005])
    # the canonical speed column is m/s, whatever else is there
    canonical = tmp_path / "canonical.csv"
    canonical.write_text("vessel_id,time,lat,lon,sog_ms,sog\nv,2024-06-03T09:00:00Z,50,7,2.5,9\n")
    assert read_all(canonical)[0]["sog_ms"].iloc[0] == 2.5


def test_global_fishing_watch_and_piraeus_layouts_map_by_name(tmp_path: Path) -> None:
    # Global Fishing Watch's AIS tables: ssvid, a timestamp, speed_knots
    stamps = pd.to_datetime(["2024-06-03T09:00:00", "2024-06-03T09:00:10"], utc=True)
    gfw = pd.DataFrame(
        {
            "ssvid": ["211000004", "211000004"],
            "timestamp": stamps,
            "lat": [50.1, 50.1],
            "lon": [7.6, 7.6005],
            "speed_knots": [6.0, 6.0],
            "course": [90.0, 90.0],
        }
    )
    gfw.to_parquet(tmp_path / "gfw.parquet")
    frame, stats = read_all(tmp_path / "gfw.parquet")
    assert stats.columns["vessel_id"] == "ssvid"
    assert stats.columns["sog"] == "speed_knots"
    np.testing.assert_allclose(frame["sog_ms"], 6.0 * KNOT_MS)
    assert list(frame["vessel_id"]) == ["211000004", "211000004"]
    # the Piraeus AIS dataset's dynamic table: t in epoch milliseconds, speed in knots
    piraeus = tmp_path / "unipi_ais_dynamic.csv"
    millis = stamps.as_unit("ms").astype("int64")
    piraeus.write_text(
        "t,vessel_id,lon,lat,heading,course,speed\n"
        + "".join(f"{t},abc123,7.60{i},50.1,90,90.0,6.0\n" for i, t in enumerate(millis))
    )
    frame, stats = read_all(piraeus)
    assert list(frame["time"]) == list(stamps)
    assert stats.time_sources == {"epoch_ms_by_magnitude": 2}
    np.testing.assert_allclose(frame["sog_ms"], 6.0 * KNOT_MS)
    np.testing.assert_allclose(frame["lon"], [7.6, 7.601])


def test_a_table_without_a_recognised_time_names_what_it_accepts(tmp_path: Path) -> None:
    path = tmp_path / "no_time.csv"
    path.write_text("mmsi,when,lat,lon\n211000003,2024-06-03T09:00:00Z,50,7\n")
    with pytest.raises(InputError, match=r"no_time\.csv: missing required column\(s\) time") as e:
        read_all(path)
    assert "'timestamp'" in str(e.value)
    assert "--columns" in str(e.value)
    assert "'when'" in str(e.value)  # the columns found


@pytest.mark.parametrize("delimiter", [";", "\t", "|"])
def test_semicolon_tab_and_pipe_separated_files_are_read_in_every_mode(
    tmp_path: Path, delimiter: str
) -> None:
    """Kystverket's layout (semicolons), then a short row that sends the reader line by line."""
    header = "mmsi;imo_nr;length;date_time_utc;lon;lat;sog;cog;true_heading;nav_status"
    rows = [
        "257000001;0;110;2024-06-03 09:00:00;7.6;50.1;5.0;10;11;0",
        "257000001;0;110;2024-06-03 09:00:10;7.6001;50.1003;5.2;10;11;0",
    ]
    clean = tmp_path / "clean.csv"
    clean.write_text("\n".join([header, *rows]).replace(";", delimiter) + "\n")
    assert detect_format(clean) == "csv"
    frame, stats = read_all(clean)
    np.testing.assert_allclose(frame["lat"], [50.1, 50.1003])
    np.testing.assert_allclose(frame["sog_ms"], [5.0 * KNOT_MS, 5.2 * KNOT_MS])
    assert list(frame["length_m"]) == [110.0, 110.0]
    assert stats.columns["time"] == "date_time_utc"
    short = tmp_path / "short.csv"
    text = [header, rows[0], "257000001;0;110", rows[1]]
    short.write_text("\n".join(text).replace(";", delimiter) + "\n")
    tolerant, short_stats = read_all(short)  # the typed read fails on the row: line by line
    assert list(tolerant["line"]) == [2, 4]
    np.testing.assert_allclose(tolerant["lat"], frame["lat"])
    assert short_stats.bad_line_problems == {"expected 10 fields, found 3": 1}
    assert short_stats.bad_lines[0].text == "257000001;0;110".replace(";", delimiter)


def test_decimal_commas_in_a_semicolon_file_are_read_and_reported(tmp_path: Path) -> None:
    """An export as a German spreadsheet writes it: semicolons, decimal commas."""
    path = tmp_path / "excel.csv"
    path.write_text(
        "MMSI;Timestamp;Latitude;Longitude;SOG;Length\n"
        "211000004;2024-06-03 09:00:00;50,1;7,6;5,0;110\n"
        "211000004;2024-06-03 09:00:10;50,1003;7,6001;5,2;110\n"
    )
    for mode in ("typed", "lines"):
        frame, stats = read_all(path, mode=mode)
        np.testing.assert_allclose(frame["lat"], [50.1, 50.1003])
        np.testing.assert_allclose(frame["lon"], [7.6, 7.6001])
        np.testing.assert_allclose(frame["sog_ms"], [5.0 * KNOT_MS, 5.2 * KNOT_MS])
        assert stats.bad_line_count == 0
        assert stats.as_dict()["dialect"] == {"delimiter": ";", "decimal": ",", "encoding": "utf-8"}
    # decimal points in a semicolon file stay points, and the report says so
    points = tmp_path / "points.csv"
    points.write_text(re.sub(r"(\d),(\d)", r"\1.\2", path.read_text()))
    frame, stats = read_all(points)
    np.testing.assert_allclose(frame["lat"], [50.1, 50.1003])
    assert stats.dialect == {"delimiter": ";", "decimal": ".", "encoding": "utf-8"}


def test_day_first_dotted_times_are_read_and_impossible_ones_counted(tmp_path: Path) -> None:
    path = tmp_path / "german.csv"
    path.write_text(
        "MMSI;Timestamp;Latitude;Longitude\n"
        "211000005;03.06.2024 09:00:00;50,1;7,6\n"
        "211000005;3.6.2024 09:01;50,1003;7,6001\n"
        "211000005;13.25.2024 09:02;50,1006;7,6002\n"  # month 25: not a time
        "211000005;2024-06-03T09:03:00Z;50,1009;7,6003\n"
    )
    frame, stats = read_all(path)
    assert list(frame["time"]) == [
        pd.Timestamp("2024-06-03T09:00:00Z"),
        pd.Timestamp("2024-06-03T09:01:00Z"),
        pd.Timestamp("2024-06-03T09:03:00Z"),
    ]
    assert list(frame["line"]) == [2, 3, 5]
    assert stats.bad_line_problems == {"unparseable time in column 'Timestamp'": 1}


def test_ids_written_as_floats_are_the_vessels_ids_and_exponents_are_bad_rows(
    tmp_path: Path,
) -> None:
    # an integer column with a gap goes out of pandas as floats: 211000005.0 is 211000005
    path = tmp_path / "floats.csv"
    path.write_text(
        "mmsi,timestamp,lat,lon,sog\n"
        "211000005.0,2024-06-03T09:00:00Z,50.1,7.6,5.0\n"
        "211000005,2024-06-03T09:00:10Z,50.1,7.6005,5.0\n"
        "211000006.,2024-06-03T09:00:20Z,50.1,7.601,5.0\n"
        "2.11E+08,2024-06-03T09:00:30Z,50.1,7.6015,5.0\n"
        "211000007.5,2024-06-03T09:00:40Z,50.1,7.602,5.0\n"
    )
    frame, stats = read_all(path)
    # integral ones are the ids a float column in Parquet gives; another is opaque text here
    # (a provider's layout with numeric MMSIs refuses it: "MMSI is not a number")
    assert list(frame["vessel_id"]) == ["211000005", "211000005", "211000006", "211000007.5"]
    # a spreadsheet's exponent has lost the id's digits: a bad row, by line and reason
    assert stats.bad_line_count == 1
    (bad,) = stats.bad_lines
    assert bad.line == 5
    assert "scientific notation" in bad.problem
    floats = pd.DataFrame(
        {
            "mmsi": [211000005.0, 211000005.0],
            "timestamp": pd.to_datetime(["2024-06-03T09:00:00", "2024-06-03T09:00:10"], utc=True),
            "lat": [50.1, 50.1],
            "lon": [7.6, 7.6005],
        }
    )
    floats.to_parquet(tmp_path / "floats.parquet")
    assert list(read_all(tmp_path / "floats.parquet")[0]["vessel_id"]) == ["211000005"] * 2
    # anonymised text ids are left as they are, a dot and all
    text = tmp_path / "text.csv"
    text.write_text(
        "vessel_id,time,lat,lon\nv.0,2024-06-03T09:00:00Z,50,7\n1e5x,2024-06-03T09:00:10Z,50,7\n"
    )
    assert list(read_all(text)[0]["vessel_id"]) == ["v.0", "1e5x"]


def test_a_quoted_line_break_keeps_every_row_at_the_line_it_starts_on(tmp_path: Path) -> None:
    path = tmp_path / "quoted.csv"
    path.write_text(
        "mmsi,timestamp,lat,lon,sog,destination\n"
        '211000001,2024-05-01T08:00:00Z,50.1,7.6,5.0,"KOBLENZ\nVIA BINGEN"\n'  # lines 2-3
        "211000001,2024-05-01T08:00:10Z,50.1001,7.6,5.0,KOBLENZ\n"  # line 4
        "211000001,2024-05-01T08:00:20Z,north,7.6,5.0,KOBLENZ\n"  # line 5: bad
        "211000001,2024-05-01T08:00:30Z,50.1003,7.6,5.0,KOBLENZ\n"  # line 6
    )
    for mode in CSV_MODES:
        frame, stats = read_all(path, mode=mode)
        assert frame["line"].tolist() == [2, 4, 6], mode
        assert [bad.line for bad in stats.bad_lines] == [5], mode
