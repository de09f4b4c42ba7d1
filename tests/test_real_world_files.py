"""AIS files as users bring them: null tokens, comment lines, static tables, newer layouts,
GeoParquet, epoch units, odd ids and bytes, compression by content, $PGHP times.

Expectations come from the fixtures' construction or from the files' own text (the $PGHP
sentences, the fathom5 comment lines), never from our reader.
"""

from __future__ import annotations

import bz2
import codecs
import gzip
import json
import lzma
import re
import zipfile
from datetime import UTC, datetime
from pathlib import Path

import geopandas
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ais_follow.errors import AisFollowError, ConfigError, InputError
from ais_follow.ingest.config import IngestOptions
from ais_follow.ingest.job import ingest
from ais_follow.ingest.readers import load_column_map, tabular
from ais_follow.interop import to_movingpandas
from ais_follow.interop.geoparquet import GEO_KEY
from tests.conftest import SAMPLE_AIS, position_sentences, tag

MC_HEADER = (
    "MMSI,BaseDateTime,LAT,LON,SOG,COG,Heading,VesselName,IMO,CallSign,VesselType,Status,"
    "Length,Width,Draft,Cargo"
)
MC2024_HEADER = (
    "mmsi,base_date_time,latitude,longitude,sog,cog,heading,vessel_name,imo,call_sign,"
    "vessel_type,status,length,width,draft,cargo,transceiver"
)
T0 = datetime(2024, 5, 1, 8, tzinfo=UTC).timestamp()


def mc_rows(n: int, sog=lambda i: "8.1", cog=lambda i: "120.0", heading=lambda i: "121") -> list:
    """MarineCadastre rows of three vessels moving slowly north (plausible jumps only)."""
    return [
        f"21100000{i % 3},2024-05-01T08:{i // 60:02d}:{i % 60:02d},"
        f"{50.1 + i * 1e-5:.6f},{7.6 + (i % 3) * 0.01:.4f},{sog(i)},{cog(i)},{heading(i)},"
        "X,,,70,,110,11.4,2.5,"
        for i in range(n)
    ]


def run(tmp_path: Path, *files: Path, **options) -> dict:
    out = tmp_path / "tracks.parquet"
    report = ingest(list(files), out, options=IngestOptions(**options))
    return report.as_dict() | {"tracks": pd.read_parquet(out)}


# ----------------------------------------------------------------- null tokens, comment lines


def test_null_tokens_in_optional_fields_keep_the_row(tmp_path: Path) -> None:
    sog = lambda i: "None" if i % 5 == 0 else "8.1"  # noqa: E731
    cog = lambda i: "null" if i % 4 == 0 else "120.0"  # noqa: E731
    heading = lambda i: " N/A " if i % 3 == 0 else ("NaN" if i % 7 == 0 else "121")  # noqa: E731
    path = tmp_path / "exacteart_style.csv"
    path.write_text(MC_HEADER + "\n" + "\n".join(mc_rows(60, sog, cog, heading)) + "\n")
    result = run(tmp_path, path)
    n_sog = sum(i % 5 == 0 for i in range(60))
    n_cog = sum(i % 4 == 0 for i in range(60))
    n_heading = sum(i % 3 == 0 or i % 7 == 0 for i in range(60))
    rows_with_token = sum(i % 5 == 0 or i % 4 == 0 or i % 3 == 0 or i % 7 == 0 for i in range(60))
    assert result["rows_in"] == result["rows_out"] == 60
    assert result["bad_lines"]["count"] == 0
    assert result["inputs"][0]["null_tokens"] == {"SOG": n_sog, "COG": n_cog, "Heading": n_heading}
    assert result["altered"]["null_token"] == rows_with_token
    tracks = result["tracks"].sort_values("source")
    line = tracks["source"].str.split(":").str[-1].astype(int) - 2  # row index i
    assert (tracks["sog_ms"].isna() == (line % 5 == 0)).all()
    assert (tracks["cog_deg"].isna() == (line % 4 == 0)).all()


def test_null_token_in_a_required_field_drops_only_that_row(tmp_path: Path) -> None:
    rows = mc_rows(10)
    fields = rows[4].split(",")
    fields[2] = "None"  # LAT
    rows[4] = ",".join(fields)
    path = tmp_path / "lat_none.csv"
    path.write_text(MC_HEADER + "\n" + "\n".join(rows) + "\n")
    result = run(tmp_path, path)
    assert result["rows_in"] == 10
    assert result["dropped"] == {"position_not_available": 1}
    assert result["rows_out"] == 9
    assert "null_token" not in result["altered"]  # a dropped row is counted once, as dropped


def test_comment_line_above_the_header_is_skipped_and_counted(real_ais: Path, tmp_path) -> None:
    path = real_ais / "fathom5" / "badTimeData.csv"
    text = path.read_text().splitlines()
    comments = [i for i, line in enumerate(text) if line.startswith("#")]
    data = [line for line in text[2:] if line.strip()]
    bad = [i + 3 for i, line in enumerate(data) if "Txx" in line]  # the file's own defect
    report = ingest([path], tmp_path / "t.parquet").as_dict()
    entry = report["inputs"][0]
    assert entry["format"] == "marinecadastre"
    assert entry["skipped"] == {"comment": len(comments)}
    assert [b["line"] for b in report["bad_lines"]["first"]] == bad
    assert report["rows_in"] == len(data) - len(bad)


def test_comment_lines_and_blanks_before_a_generic_header(tmp_path: Path) -> None:
    path = tmp_path / "commented.csv"
    path.write_text(
        "# exported 2024-05-01, by hand\n\n# columns: see README\n"
        "vessel_id,time,lat,lon\n211000001,2024-05-01T08:00:00Z,50.1,7.6\n"
        "211000001,2024-05-01T08:00:10Z,50.1001,7.6\n"
    )
    result = run(tmp_path, path)
    assert result["inputs"][0]["skipped"] == {"comment": 2, "blank": 1}
    assert result["rows_out"] == 2
    assert sorted(result["tracks"]["source"].str.split(":").str[-1]) == ["5", "6"]


def test_malformed_mmsi_is_a_bad_line_in_the_provider_presets(real_ais: Path, tmp_path) -> None:
    path = real_ais / "fathom5" / "badMMSIData.csv"
    malformed = [
        i + 1
        for i, line in enumerate(path.read_text().splitlines())
        if not line.startswith("#") and re.match(r"^\d*[^\d,]+\d*,", line) and i > 1
    ]
    assert len(malformed) == 1  # the file says: malformed MMSI in FIRST
    report = ingest([path], tmp_path / "t.parquet").as_dict()
    assert [b["line"] for b in report["bad_lines"]["first"]] == malformed
    assert report["bad_lines"]["by_problem"] == {"MMSI is not a number in column 'MMSI'": 1}


def test_an_mmsi_of_other_digits_than_ascii_is_a_bad_line(tmp_path: Path) -> None:
    """Python's str.isdigit takes Arabic-Indic or superscript digits; an MMSI is 0-9."""
    path = tmp_path / "digits.csv"
    header = "MMSI,BaseDateTime,LAT,LON,SOG,COG,Heading\n"
    rows = [
        "211000001,2024-05-01T08:00:00,50.1,7.6,5.0,90.0,90",
        "\u0662\u0661\u0661000002,2024-05-01T08:00:00,50.1,7.6,5.0,90.0,90",
        "21100000\u00b3,2024-05-01T08:00:00,50.1,7.6,5.0,90.0,90",
        "211000001,2024-05-01T08:00:10,50.1001,7.6,5.0,90.0,90",
    ]
    path.write_text(header + "\n".join(rows) + "\n", encoding="utf-8")
    report = ingest([path], tmp_path / "t.parquet").as_dict()
    assert [b["line"] for b in report["bad_lines"]["first"]] == [3, 4]
    assert report["bad_lines"]["by_problem"] == {"MMSI is not a number in column 'MMSI'": 2}
    assert report["rows_out"] == 2


# ----------------------------------------------------------------- layouts and static tables


def test_newer_marinecadastre_layout_is_detected(tmp_path: Path) -> None:
    path = tmp_path / "AIS_2024_05_01.csv"
    rows = [
        f"21100000{i % 2},2024-05-01 08:00:{i:02d},{50.1 + i * 1e-5:.5f},7.6,10.0,120,121,X,,,"
        f"70,0,110,11.4,2.5,,A"
        for i in range(30)
    ]
    path.write_text(MC2024_HEADER + "\n" + "\n".join(rows) + "\n")
    result = run(tmp_path, path)
    assert result["inputs"][0]["format"] == "marinecadastre"
    assert result["settings"]["format"] == "auto"
    tracks = result["tracks"]
    assert len(tracks) == 30
    assert np.allclose(tracks["sog_ms"], 10.0 * 1852 / 3600)
    assert (tracks["length_m"] == 110).all()
    assert (tracks["ship_type"] == 70).all()
    assert tracks["time"].min() == pd.Timestamp("2024-05-01T08:00:00Z")


def positions_csv(tmp_path: Path) -> Path:
    path = tmp_path / "positions.csv"
    rows = [
        f"21100000{i % 2},2024-05-01T08:00:{i:02d}Z,{50.1 + i * 1e-5:.5f},7.6,4.0"
        for i in range(30)
    ]
    path.write_text("vessel_id,time,lat,lon,sog_ms\n" + "\n".join(rows) + "\n")
    return path


def test_static_tables_join_by_vessel_id_and_as_of_time(tmp_path: Path) -> None:
    static = tmp_path / "vessels.csv"
    static.write_text(
        "MMSI,Length,Width,Draft,VesselType\n211000000,110,11.4,2.5,79\n211000001,135,11.45,3.1,80\n"
    )
    changes = tmp_path / "draught_changes.parquet"
    pq.write_table(
        pa.table(
            {
                "mmsi": ["211000000"],
                "valid_from": pa.array([pd.Timestamp("2024-05-01T08:00:15Z")]),
                "draught": [2.9],
            }
        ),
        changes,
    )
    result = run(tmp_path, positions_csv(tmp_path), static_files=(static, changes))
    tracks = result["tracks"]
    first = tracks[tracks["vessel_id"] == "211000000"]
    second = tracks[tracks["vessel_id"] == "211000001"]
    assert (first["length_m"] == 110).all()
    assert (second["length_m"] == 135).all()
    assert (second["beam_m"] == 11.45).all()
    assert (second["ship_type"] == 80).all()
    later = first["time"] >= pd.Timestamp("2024-05-01T08:00:15Z")
    assert (first.loc[later, "draught_m"] == 2.9).all()
    assert (first.loc[~later, "draught_m"] == 2.5).all()
    assert [i["static_records"] for i in result["inputs"]] == [0, 2, 1]
    assert [i["format"] for i in result["inputs"]] == ["csv", "static_csv", "static_parquet"]


def test_static_table_with_a_column_map_and_bad_tables(tmp_path: Path) -> None:
    static = tmp_path / "fleet.csv"
    static.write_text("ship,loa_m\n211000001,86\n")
    cmap = tmp_path / "fleet.toml"
    cmap.write_text('[columns]\nvessel_id = "ship"\nlength_m = "loa_m"\n')
    result = run(
        tmp_path,
        positions_csv(tmp_path),
        static_files=(static,),
        static_column_map=load_column_map(cmap, kind="static"),
    )
    tracks = result["tracks"]
    assert (tracks.loc[tracks["vessel_id"] == "211000001", "length_m"] == 86).all()
    assert tracks.loc[tracks["vessel_id"] == "211000000", "length_m"].isna().all()
    with pytest.raises(InputError, match=r"fleet\.csv: no vessel id column"):
        run(tmp_path, positions_csv(tmp_path), static_files=(static,))
    static.write_text("mmsi,loa_m\n211000001,86\n")
    with pytest.raises(InputError, match="no static field recognised"):
        run(tmp_path, positions_csv(tmp_path), static_files=(static,))
    no_id = tmp_path / "no_id.csv"
    no_id.write_text("name,length\nA,86\n")
    with pytest.raises(InputError, match=r"no_id\.csv.*no vessel id column"):
        run(tmp_path, positions_csv(tmp_path), static_files=(no_id,))
    with pytest.raises(ConfigError, match="required column"):
        load_column_map(cmap)  # a positions map needs time, lat and lon


# ----------------------------------------------------------------- GeoParquet and movingpandas


def test_geoparquet_points_in_any_crs_are_read_as_positions(tmp_path: Path) -> None:
    lon = 7.6 + np.arange(6) * 1e-4
    lat = 50.1 + np.arange(6) * 2e-4
    frame = geopandas.GeoDataFrame(
        {
            "vessel_id": ["211000001"] * 6,
            "time": pd.date_range("2024-05-01", periods=6, freq="10s", tz="UTC"),
        },
        geometry=geopandas.points_from_xy(lon, lat),
        crs=4326,
    ).to_crs(32632)
    path = tmp_path / "utm.parquet"
    frame.to_parquet(path)
    tracks = run(tmp_path, path)["tracks"]
    assert np.allclose(tracks["lon"], lon, atol=1e-9)
    assert np.allclose(tracks["lat"], lat, atol=1e-9)


def test_geoparquet_with_an_undefined_crs_is_refused(tmp_path: Path) -> None:
    import shapely

    table = pa.table(
        {
            "vessel_id": ["1"],
            "time": pa.array([pd.Timestamp("2024-05-01", tz="UTC")]),
            "geometry": pa.array([shapely.to_wkb(shapely.Point(7.6, 50.1))], pa.binary()),
        }
    )
    column = {"encoding": "WKB", "geometry_types": ["Point"], "crs": None}  # crs: null
    meta = {"version": "1.0.0", "primary_column": "geometry", "columns": {"geometry": column}}
    path = tmp_path / "nocrs.parquet"
    pq.write_table(table.replace_schema_metadata({GEO_KEY: json.dumps(meta).encode()}), path)
    with pytest.raises(InputError, match="CRS is undefined"):
        run(tmp_path, path)
    del column["crs"]  # no crs key at all: OGC:CRS84, longitude then latitude
    pq.write_table(table.replace_schema_metadata({GEO_KEY: json.dumps(meta).encode()}), path)
    tracks = run(tmp_path, path)["tracks"]
    assert tracks["lon"].tolist() == pytest.approx([7.6])
    assert tracks["lat"].tolist() == pytest.approx([50.1])


def test_tracks_with_geo_are_geoparquet_and_to_movingpandas(tmp_path: Path) -> None:
    out = tmp_path / "tracks.parquet"
    ingest([positions_csv(tmp_path)], out, options=IngestOptions(geo=True))
    frame = geopandas.read_parquet(out)
    assert frame.crs.equals("OGC:CRS84") or frame.crs.to_epsg() == 4326
    assert np.allclose(frame.geometry.x, frame["lon"])
    assert np.allclose(frame.geometry.y, frame["lat"])
    plain = pd.read_parquet(out).drop(columns="geometry")
    ingest([positions_csv(tmp_path)], tmp_path / "plain.parquet")
    pd.testing.assert_frame_equal(plain, pd.read_parquet(tmp_path / "plain.parquet"))
    assert GEO_KEY not in (pq.read_schema(tmp_path / "plain.parquet").metadata or {})
    collection = to_movingpandas(out)
    assert len(collection) == 2
    assert {t.id for t in collection} == {"211000000", "211000001"}


def test_events_are_geoparquet_with_follower_and_leader_positions(tmp_path: Path) -> None:
    from ais_follow.events.job import run_extract
    from ais_follow.resources import SAMPLE_AXIS, bundled
    from ais_follow.river.axis import load_axis

    root = Path(__file__).resolve().parents[1] / "sample_data" / "synthetic"
    tracks = pd.read_parquet(root / "ais.parquet")
    first_hour = tracks[tracks["time"] < tracks["time"].min() + pd.Timedelta("1h")]
    first_hour.to_parquet(tmp_path / "ais.parquet")
    result = run_extract([tmp_path / "ais.parquet"], tmp_path / "events.parquet")
    frame = geopandas.read_parquet(tmp_path / "events.parquet")
    assert len(frame) == len(result.samples) > 0
    assert np.allclose(frame.geometry.x, frame["follower_lon"])
    assert np.allclose(frame.geometry.y, frame["follower_lat"])
    # the positions lie where the axis places the samples: follower km and offset
    axis = load_axis(bundled(SAMPLE_AXIS))
    where = axis.locate(frame["follower_lat"].to_numpy(), frame["follower_lon"].to_numpy())
    assert np.allclose(where.km, frame["km"], atol=0.05)
    ahead = axis.locate(frame["leader_lat"].to_numpy(), frame["leader_lon"].to_numpy())
    sign = np.where(frame["direction"] == "downstream", 1.0, -1.0)
    along_m = sign * (ahead.chainage_m - where.chainage_m)  # antenna to antenna, ahead
    assert (along_m > frame["gap_m"] * 0.5).all()
    trajectories = to_movingpandas(frame)
    sizes = frame["event_id"].value_counts()
    assert len(trajectories) == (sizes >= 2).sum()  # movingpandas needs two points or more
    assert {t.id for t in trajectories} == set(sizes.index[sizes >= 2])
    with pytest.raises(AisFollowError, match="not aisfollow tracks"):
        to_movingpandas(pd.DataFrame({"x": [1]}))


# ----------------------------------------------------------------- types


def test_epoch_times_read_by_magnitude_or_in_their_declared_unit(tmp_path: Path) -> None:
    seconds = 1714550400 + np.arange(5) * 10
    expected = list(pd.to_datetime(seconds, unit="s", utc=True))
    table = pa.table(
        {
            "vessel_id": ["211000001"] * 5,
            "time": pa.array(seconds),
            "lat": 50.1 + np.arange(5) * 1e-4,
            "lon": [7.6] * 5,
        }
    )
    path = tmp_path / "epoch.parquet"
    # without a map: seconds, milliseconds and float seconds by their magnitude, each counted
    for values, unit in (
        (seconds, "epoch_s"),
        (seconds * 1000, "epoch_ms"),
        (seconds * 10**6, "epoch_us"),  # as Spark and Kafka write them
        (seconds * 10**9, "epoch_ns"),  # as pandas' .astype("int64") of its times writes them
        (seconds.astype(float), "epoch_s"),
    ):
        pq.write_table(table.set_column(1, "time", pa.array(values)), path)
        result = run(tmp_path, path)
        assert list(result["tracks"]["time"]) == expected
        assert result["inputs"][0]["time_sources"] == {f"{unit}_by_magnitude": 5}
    # integer counts are read exactly, to the nanosecond (a float's 1.7e18 holds 256 ns steps)
    exact = seconds * 10**9 + np.array([0, 1, 123_456_789, 999_999_999, 7])
    for values in (exact // 10**6, exact // 10**3, exact):
        pq.write_table(table.set_column(1, "time", pa.array(values)), path)
        ns = run(tmp_path, path)["tracks"]["time"].astype("int64").to_numpy()
        np.testing.assert_array_equal(ns, values * (exact[0] // values[0]))
    # a declared unit is taken as declared, whatever the magnitude says
    for unit, scale in (
        ("epoch_s", 1),
        ("epoch_ms", 1000),
        ("epoch_us", 10**6),
        ("unix_ns", 10**9),
    ):
        pq.write_table(table.set_column(1, "time", pa.array(seconds * scale)), path)
        cmap = tmp_path / "map.toml"
        cmap.write_text(
            '[columns]\nvessel_id="vessel_id"\ntime="time"\nlat="lat"\nlon="lon"\n'
            f'[units]\ntime="{unit}"\n'
        )
        result = run(tmp_path, path, column_map=load_column_map(cmap))
        assert list(result["tracks"]["time"]) == expected
        assert result["inputs"][0]["time_sources"] == {}
    # numbers that are no time of 2000 to 2100 in either unit, or in both, are refused by name
    since_midnight = np.arange(5) * 10.0 + 32400.0
    mixed = np.array([seconds[0], seconds[1] * 1000, seconds[2], seconds[3], seconds[4]])
    for values, low in ((since_midnight, "32400"), (mixed, str(seconds[0]))):
        pq.write_table(table.set_column(1, "time", pa.array(values)), path)
        with pytest.raises(InputError, match=rf"epoch\.parquet.*'time' holds numbers.*from {low}"):
            run(tmp_path, path)
    # a CSV's column of nothing but numbers, NARI's names (time 't', speed in knots)
    csv_path = tmp_path / "nari_dynamic.csv"
    csv_path.write_text(
        "sourcemmsi,navigationalstatus,rateofturn,speedoverground,courseoverground,"
        "trueheading,lon,lat,t\n"
        + "".join(f"245257000,0,0,8.0,120.5,121,-4.4,48.300{i},{seconds[i]}\n" for i in range(5))
    )
    result = run(tmp_path, csv_path)
    tracks = result["tracks"]
    assert list(tracks["time"]) == expected
    assert tracks["sog_ms"].to_numpy() == pytest.approx(8.0 * 1852.0 / 3600.0)
    assert tracks["lat"].to_numpy() == pytest.approx(48.3 + np.arange(5) * 1e-4)
    assert result["inputs"][0]["columns"]["time"] == "t"
    assert result["inputs"][0]["time_sources"] == {"epoch_s_by_magnitude": 5}
    csv_path.write_text("vessel_id,time,lat,lon\n211000001,86399,50.1,7.6\n")
    with pytest.raises(InputError, match=r"nari_dynamic\.csv.*holds bare numbers from 86399"):
        run(tmp_path, csv_path)


def test_a_file_whose_chunks_hold_epoch_times_in_two_units_is_refused(tmp_path: Path) -> None:
    from ais_follow.ingest.readers.base import ReadStats
    from ais_follow.ingest.readers.tabular import iter_parquet

    seconds = 1714550400 + np.arange(10) * 10
    table = pa.table(
        {
            "vessel_id": ["211000001"] * 10,
            "time": pa.array(np.where(np.arange(10) < 5, seconds, seconds * 1000)),
            "lat": 50.1 + np.arange(10) * 1e-4,
            "lon": [7.6] * 10,
        }
    )
    path = tmp_path / "two_units.parquet"
    pq.write_table(table, path)
    # read in chunks of five, each chunk's unit alone is clear; together they disagree
    stats = ReadStats(str(path), "parquet")
    with pytest.raises(InputError, match="epoch_ms by its magnitude from here on") as raised:
        list(iter_parquet(path, None, 0, stats, batch_rows=5))
    assert raised.value.line == 6
    assert str(path) in str(raised.value)
    # in chunks that each hold one unit and agree, every chunk is counted
    pq.write_table(table.set_column(1, "time", pa.array(seconds)), path)
    stats = ReadStats(str(path), "parquet")
    frames = list(iter_parquet(path, None, 0, stats, batch_rows=5))
    assert sum(len(frame) for frame in frames) == 10
    assert stats.time_sources == {"epoch_s_by_magnitude": 10}


def test_float_and_binary_vessel_ids(tmp_path: Path) -> None:
    ids = [211000001.0, np.nan, 1e20, 211000001.7, 211000002.0, np.inf]
    n = len(ids)
    table = pa.table(
        {
            "vessel_id": pa.array(ids),
            "time": pa.array(pd.date_range("2024-05-01", periods=n, freq="10s", tz="UTC")),
            "lat": 50.1 + np.arange(n) * 1e-4,
            "lon": [7.6] * n,
        }
    )
    path = tmp_path / "float_ids.parquet"
    pq.write_table(table, path)
    result = run(tmp_path, path)
    assert sorted(result["tracks"]["vessel_id"]) == ["211000001", "211000002"]
    assert result["dropped"] == {"no_vessel_id": 1}
    assert result["bad_lines"]["by_problem"] == {
        "vessel id is not an integer in column 'vessel_id'": 3
    }
    binary = table.set_column(
        0,
        "vessel_id",
        pa.array([b"211000001", None, b"21100\xe9002", b"2", b"3", b"4"], pa.binary()),
    )
    pq.write_table(binary, path)
    result = run(tmp_path, path)
    assert result["bad_lines"]["by_problem"] == {
        "vessel id is not UTF-8 text in column 'vessel_id'": 1
    }
    assert result["dropped"] == {"no_vessel_id": 1}
    assert sorted(result["tracks"]["vessel_id"]) == ["2", "211000001", "3", "4"]


def test_undecodable_bytes_are_counted_bad_lines(tmp_path: Path) -> None:
    path = tmp_path / "latin1.csv"
    path.write_bytes(
        "vessel_id,time,lat,lon,name\n211000001,2024-05-01T08:00:00Z,50.1,7.6,K\xf6ln\n"
        "21100\xe9002,2024-05-01T08:00:10Z,50.1,7.6,x\n"
        "211000001,2024-05-01T08:00:20Z,50.1001,7.6,ok\n".encode("latin-1")
    )
    result = run(tmp_path, path)
    assert result["bad_lines"]["by_problem"] == {"undecodable bytes (not UTF-8)": 1}
    assert result["bad_lines"]["first"][0]["line"] == 3
    assert result["rows_out"] == 2  # the latin-1 byte in an unused column does no harm
    assert set(result["tracks"]["vessel_id"]) == {"211000001"}


def test_impossible_speeds_and_dimensions_become_missing(tmp_path: Path) -> None:
    path = tmp_path / "odd.csv"
    path.write_text(
        "vessel_id,time,lat,lon,sog_ms,length_m,beam_m,draught_m\n"
        "211000001,2024-05-01T08:00:00Z,50.1,7.6,inf,-5,11,2.5\n"
        "211000001,2024-05-01T08:00:10Z,50.1001,7.6,1e308,110,0,30\n"
        "211000001,2024-05-01T08:00:20Z,50.1002,7.6,3,2000,11,nan\n"
        "211000001,2024-05-01T08:00:30Z,50.1003,7.6,-1,110,11,2.5\n"
    )
    result = run(tmp_path, path)
    tracks = result["tracks"]
    assert tracks["sog_ms"].isna().tolist() == [True, True, False, True]
    assert result["altered"]["sog_out_of_range"] == 3
    assert result["altered"]["length_m_out_of_range"] == 2
    assert result["altered"]["beam_m_not_available"] == 1
    assert result["altered"]["draught_m_out_of_range"] == 1
    assert np.isfinite(
        tracks[["length_m", "beam_m", "draught_m"]].to_numpy(float)[
            ~tracks[["length_m", "beam_m", "draught_m"]].isna().to_numpy()
        ]
    ).all()
    assert (tracks["length_m"].dropna() == 110).all()


def test_times_beyond_2262_and_huge_fields_are_bad_lines(tmp_path: Path) -> None:
    path = tmp_path / "future.csv"
    path.write_text(
        "vessel_id,time,lat,lon,note\n211000001,2024-05-01T08:00:00Z,50.1,7.6,a\n"
        "211000001,2300-01-01T00:00:00Z,50.1,7.6,b\n"
        f"211000001,2024-05-01T08:00:10Z,50.1001,7.6,{'x' * 200_000}\n"
        "211000001,2024-05-01T08:00:20Z,50.1002,7.6\n"  # too short: line by line
        "211000001,2024-05-01T08:00:30Z,50.1003,7.6,d\n"
        "211000001,2024-05-01T08:00:40Z,50.1004,7.6,e\n"
        "211000001,2024-05-01T08:00:50Z,50.1005,7.6,f\n"
    )
    result = run(tmp_path, path)
    problems = {(b["line"], b["problem"].split(" (")[0]) for b in result["bad_lines"]["first"]}
    assert problems == {
        (3, "time outside 1677 to 2262 in column 'time'"),
        (4, "unreadable CSV row"),
        (5, "expected 5 fields, found 4"),
    }
    assert result["rows_out"] == 4


# ----------------------------------------------------------------- compression, NMEA, counting


@pytest.mark.parametrize(
    ("compress", "name"),
    [
        (gzip.compress, "positions.data"),
        (bz2.compress, "positions.csv"),
        (lzma.compress, "positions.xz"),
        ("zstd", "positions.csv.zst"),
    ],
)
def test_compression_is_recognised_by_content(tmp_path: Path, compress, name: str) -> None:
    plain = positions_csv(tmp_path)
    data = plain.read_bytes()
    path = tmp_path / name
    if compress == "zstd":
        with pa.output_stream(str(path), compression="zstd") as stream:
            stream.write(data)
    else:
        path.write_bytes(compress(data))
    expected = run(tmp_path, plain)["tracks"].drop(columns="source")
    pd.testing.assert_frame_equal(run(tmp_path, path)["tracks"].drop(columns="source"), expected)


def test_compressed_nmea_and_blank_lines_before_it(tmp_path: Path) -> None:
    sentences = [
        tag(position_sentences(211000001, 50.1 + i * 1e-4, 7.6)[0], T0 + 10 * i) for i in range(5)
    ]
    path = tmp_path / "log.nmea.gz"
    path.write_bytes(gzip.compress(("\n" * 300 + "\n".join(sentences) + "\n").encode()))
    result = run(tmp_path, path)
    assert result["inputs"][0]["format"] == "nmea"
    assert result["inputs"][0]["skipped"]["blank"] == 300
    assert result["rows_out"] == 5


def test_byte_order_marks_and_utf16_text_read_as_utf8(tmp_path: Path) -> None:
    """A spreadsheet's "Unicode text" (UTF-16, tabs) and UTF-8 with a mark read as plain UTF-8."""
    plain = positions_csv(tmp_path)
    text = plain.read_text()
    tabbed = text.replace(",", "\t")
    variants = {
        "bom.csv": (codecs.BOM_UTF8 + text.encode(), "utf-8-sig"),
        "unicode.txt": (codecs.BOM_UTF16_LE + tabbed.encode("utf-16-le"), "utf-16-le"),
        "unicode_be.txt.gz": (
            gzip.compress(codecs.BOM_UTF16_BE + tabbed.encode("utf-16-be")),
            "utf-16-be",
        ),
    }
    expected = run(tmp_path, plain)["tracks"]
    assert run(tmp_path, plain)["inputs"][0]["dialect"]["encoding"] == "utf-8"
    for name, (data, encoding) in variants.items():
        path = tmp_path / name
        path.write_bytes(data)
        got = run(tmp_path, path)
        pd.testing.assert_frame_equal(
            got["tracks"].drop(columns="source"), expected.drop(columns="source")
        )
        lines = got["tracks"]["source"].str.rsplit(":", n=1).str[1]
        assert lines.tolist() == expected["source"].str.rsplit(":", n=1).str[1].tolist()
        assert got["inputs"][0]["dialect"]["encoding"] == encoding
    # a character UTF-16 cannot hold (a lone surrogate) is a bad line of its own, not a lost file
    broken = tmp_path / "broken.txt"
    rows = tabbed.encode("utf-16-le").split("\n".encode("utf-16-le"))
    rows[3] = rows[3][:2] + b"\x00\xd8" + rows[3][2:]  # an unpaired high surrogate
    broken.write_bytes(codecs.BOM_UTF16_LE + "\n".encode("utf-16-le").join(rows))
    got = run(tmp_path, broken)
    assert got["bad_lines"]["by_problem"] == {"undecodable bytes (not UTF-8)": 1}
    assert got["bad_lines"]["first"][0]["line"] == 4
    assert got["rows_out"] == len(expected) - 1
    # UTF-16 without its mark cannot be told from binary: a clear error, not a column list
    unmarked = tmp_path / "unmarked.txt"
    unmarked.write_bytes(tabbed.encode("utf-16-le"))
    with pytest.raises(InputError, match=r"unmarked\.txt.*UTF-16 text without its byte-order"):
        run(tmp_path, unmarked)
    # NMEA behind a UTF-8 mark: its first sentence is read, not a bad line
    sentences = [
        tag(position_sentences(211000001, 50.1 + i * 1e-4, 7.6)[0], T0 + 10 * i) for i in range(5)
    ]
    nmea = tmp_path / "bom.nmea"
    nmea.write_bytes(codecs.BOM_UTF8 + ("\n".join(sentences) + "\n").encode())
    got = run(tmp_path, nmea)
    assert got["inputs"][0]["format"] == "nmea"
    assert (got["rows_out"], got["bad_lines"]["count"]) == (5, 0)


def test_truncated_compressed_file_is_a_clear_error(tmp_path: Path) -> None:
    data = positions_csv(tmp_path).read_bytes() * 300
    for name, packed in (("cut.csv.gz", gzip.compress(data)), ("cut.nmea.xz", lzma.compress(data))):
        path = tmp_path / name
        path.write_bytes(packed[: len(packed) // 2])
        with pytest.raises(InputError, match=f"{name}.*(truncated or corrupt|cannot read)"):
            run(tmp_path, path)


def _zipped(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return path


def test_a_zip_archive_of_one_file_is_read_as_that_file(tmp_path: Path) -> None:
    """As the DMA (aisdk-YYYY-MM-DD.zip) and MarineCadastre publish their daily files."""
    plain = positions_csv(tmp_path)
    expected = run(tmp_path, plain)["tracks"].drop(columns="source")
    # a macOS archiver's metadata and a folder entry do not count as files
    members = {
        "day/": b"",
        "day/aisdk-2024-05-01.csv": plain.read_bytes(),
        "__MACOSX/day/._aisdk-2024-05-01.csv": b"\x00\x05\x16\x07",
    }
    archive = _zipped(tmp_path / "aisdk-2024-05-01.data", members)  # found by content
    result = run(tmp_path, archive)
    pd.testing.assert_frame_equal(result["tracks"].drop(columns="source"), expected)
    assert result["inputs"][0]["archive_member"] == "day/aisdk-2024-05-01.csv"
    assert result["inputs"][0]["format"] == "csv"
    assert run(tmp_path, plain)["inputs"][0]["archive_member"] is None
    # an NMEA log in an archive
    sentences = [
        tag(position_sentences(211000001, 50.1 + i * 1e-4, 7.6)[0], T0 + 10 * i) for i in range(5)
    ]
    log = _zipped(tmp_path / "log.zip", {"log.nmea": ("\n".join(sentences) + "\n").encode()})
    result = run(tmp_path, log)
    assert result["inputs"][0]["format"] == "nmea"
    assert result["rows_out"] == 5


def test_zip_archives_that_are_not_one_readable_file_are_clear_errors(tmp_path: Path) -> None:
    data = positions_csv(tmp_path).read_bytes()
    two = _zipped(tmp_path / "two.zip", {"a.csv": data, "b.csv": data})
    with pytest.raises(InputError, match=r"two\.zip: a ZIP archive of 2 files \(a\.csv, b\.csv\)"):
        run(tmp_path, two)
    empty = _zipped(tmp_path / "empty.zip", {"folder/": b""})
    with pytest.raises(InputError, match=r"empty\.zip: a ZIP archive of 0 files \(none\)"):
        run(tmp_path, empty)
    whole = _zipped(tmp_path / "whole.zip", {"a.csv": data * 200}).read_bytes()
    cut = tmp_path / "cut.zip"
    cut.write_bytes(whole[: len(whole) // 2])  # no central directory left
    with pytest.raises(InputError, match=r"cut\.zip: cannot read as a ZIP archive"):
        run(tmp_path, cut)
    flipped = bytearray(whole)
    middle = len(whole) // 3  # inside the member's compressed data, the directory intact
    flipped[middle : middle + 8] = bytes(b ^ 0xFF for b in flipped[middle : middle + 8])
    cut.write_bytes(bytes(flipped))
    with pytest.raises(InputError, match=r"cut\.zip: truncated or corrupt zip data"):
        run(tmp_path, cut)
    nested = _zipped(tmp_path / "nested.zip", {"day.csv.gz": gzip.compress(data)})
    with pytest.raises(
        InputError, match=r"nested\.zip: 'day\.csv\.gz' in the ZIP .* is itself gzip"
    ):
        run(tmp_path, nested)
    table = tmp_path / "tracks.parquet"
    pq.write_table(pa.table({"vessel_id": ["a"], "time": ["2024-05-01T08:00:00Z"]}), table)
    parquet_zip = _zipped(tmp_path / "tracks.parquet.zip", {"tracks.parquet": table.read_bytes()})
    for packed in (parquet_zip, tmp_path / "tracks.parquet.gz"):
        if packed.suffix == ".gz":
            packed.write_bytes(gzip.compress(table.read_bytes()))
        with pytest.raises(InputError, match=r"a Parquet file inside (zip|gzip) compression"):
            run(tmp_path, packed)


def test_spreadsheets_are_named_as_such_with_what_to_do(tmp_path: Path) -> None:
    xlsx = _zipped(
        tmp_path / "export.xlsx",
        {"[Content_Types].xml": b"<x/>", "xl/workbook.xml": b"<x/>", "xl/worksheets/s1.xml": b""},
    )
    ods = _zipped(
        tmp_path / "export.ods",
        {"mimetype": b"application/vnd.oasis.opendocument.spreadsheet", "content.xml": b"<x/>"},
    )
    xls = tmp_path / "export.xls"
    xls.write_bytes(b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1" + bytes(504))
    for path, kind in (
        (xlsx, r"Excel workbook \(\.xlsx\)"),
        (ods, "OpenDocument"),
        (xls, "Excel 97-2003"),
    ):
        with pytest.raises(InputError, match=rf"export\.\w+: an {kind}.*save its sheet as CSV"):
            run(tmp_path, path)


def _gatehouse_time(line: str) -> float:
    fields = line.split("*")[0].split(",")
    y, mo, d, h, mi, s, ms = (int(f) for f in fields[2:9])
    return datetime(y, mo, d, h, mi, s, tzinfo=UTC).timestamp() + ms / 1000


def test_dma_stream_takes_every_time_from_its_pghp_sentence(real_ais: Path, tmp_path) -> None:
    path = real_ais / "dma_aislib" / "stream_example.txt"
    lines = path.read_text().splitlines()
    expected: dict[int, float] = {}
    for number, line in enumerate(lines[1:], start=2):
        if "VD" in line[:7] and lines[number - 2].startswith("$PGHP"):
            expected[number] = _gatehouse_time(lines[number - 2])
    assert len(expected) > 3000
    result = run(tmp_path, path)
    entry = result["inputs"][0]
    assert entry["skipped"]["gatehouse_time_sentence"] == sum(x.startswith("$PGHP") for x in lines)
    tracks = result["tracks"]
    line_of = tracks["source"].str.split(":").str[-1].astype(int)
    stamped = line_of.isin(list(expected))
    assert stamped.mean() > 0.99
    seconds = tracks["time"].astype("int64") / 1e9
    want = line_of[stamped].map(expected)
    assert np.allclose(seconds[stamped], want, atol=1e-6)
    assert "time_from_previous_line" not in result["altered"]
    assert entry["time_sources"]["gatehouse_pghp"] >= stamped.sum()
    # rows at lat 91 / lon 181 are dropped and never also counted as altered
    assert result["dropped"]["position_not_available"] > 0
    assert not {"lat_not_available", "lon_not_available"} & set(result["altered"])
    assert result["rows_in"] == result["rows_out"] + sum(result["dropped"].values())


@pytest.mark.parametrize(
    ("name", "modes"),
    [("track.csv", ("typed", "text", "lines")), ("badTimeData.csv", ("text", "lines"))],
)
def test_every_csv_mode_reads_the_same(real_ais: Path, name: str, modes: tuple) -> None:
    from ais_follow.ingest.readers import ReadStats
    from ais_follow.ingest.readers.formats import MARINECADASTRE
    from ais_follow.ingest.readers.tabular import iter_csv

    path = real_ais / "fathom5" / name
    frames, bad = [], []
    for mode in modes:
        stats = ReadStats(str(path), "marinecadastre")
        chunks = list(iter_csv(path, MARINECADASTRE, 0, stats, mode=mode))
        frames.append(pd.concat(chunks, ignore_index=True))
        bad.append([(b.line, b.problem) for b in stats.bad_lines])
    for frame, listed in zip(frames[1:], bad[1:], strict=True):
        pd.testing.assert_frame_equal(frame, frames[0])
        assert listed == bad[0]
    assert len(frames[0]) > 0


def test_cli_static_and_geo(tmp_path: Path) -> None:
    from aisfollow_cli.main import app
    from typer.testing import CliRunner

    static = tmp_path / "vessels.csv"
    static.write_text("mmsi,length\n211000001,86\n")
    out = tmp_path / "tracks.parquet"
    args = ["ingest", str(positions_csv(tmp_path)), "--static", str(static), "--out", str(out)]
    args += ["--geo", "--quiet", "--report", str(tmp_path / "cleaning.json")]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    frame = geopandas.read_parquet(out)
    assert (frame.loc[frame["vessel_id"] == "211000001", "length_m"] == 86).all()
    report = json.loads((tmp_path / "cleaning.json").read_text())
    assert report["settings"]["static_files"] == [str(static)]
    assert report["settings"]["geo"] is True


@pytest.mark.parametrize("name", ["ten.csv", "track.csv"])
def test_fathom5_rows_are_read_as_written(real_ais: Path, tmp_path: Path, name: str) -> None:
    import csv

    path = real_ais / "fathom5" / name
    with path.open() as handle:
        rows = list(csv.DictReader(line for line in handle if not line.startswith("#")))
    result = run(tmp_path, path)
    assert result["rows_in"] == len(rows)
    assert result["bad_lines"]["count"] == 0
    tracks = result["tracks"]
    by_line = {int(s.split(":")[-1]): i for i, s in enumerate(tracks["source"])}
    for number, row in enumerate(rows, start=2):
        if number not in by_line:
            continue  # dropped by a counted rule
        got = tracks.iloc[by_line[number]]
        assert got["vessel_id"] == row["MMSI"]
        assert got["time"] == pd.Timestamp(row["BaseDateTime"], tz="UTC")
        assert got["lat"] == float(row["LAT"])
        assert got["lon"] == float(row["LON"])
        assert got["sog_ms"] == pytest.approx(float(row["SOG"]) * 1852 / 3600)
        heading = float(row["Heading"])
        assert np.isnan(got["heading_deg"]) if heading == 511 else got["heading_deg"] == heading
        if row["Length"]:
            assert got["length_m"] == float(row["Length"])
    assert len(tracks) + sum(result["dropped"].values()) == len(rows)


def test_fathom5_bad_headers_name_the_missing_column(real_ais: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"badHeaders\.csv.*'BaseDateTime' \(time\)"):
        run(tmp_path, real_ais / "fathom5" / "badHeaders.csv")


@pytest.mark.parametrize("streamed", [False, True])
def test_blank_lines_inside_the_data_keep_the_line_numbers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, streamed: bool
) -> None:
    """Files joined with a blank line between them: each row keeps its own line."""
    if streamed:  # the path of files above WHOLE_FILE_BYTES, in several blocks
        monkeypatch.setattr(tabular, "WHOLE_FILE_BYTES", 0)
        monkeypatch.setattr(tabular, "CSV_BLOCK_BYTES", 256)
    rows = [f"211000001,2024-05-01T08:00:{i:02d}Z,{50.1 + i * 1e-5:.5f},7.6,4.0" for i in range(20)]
    rows[15] = rows[15].replace(",7.6,", ",east,")  # line 18 below: a bad line
    path = tmp_path / "joined.csv"
    path.write_text(
        "vessel_id,time,lat,lon,sog_ms\n"
        + "\n".join(rows[:10])
        + "\n\n"
        + "\n".join(rows[10:])
        + "\n"
    )
    static = tmp_path / "vessels.csv"
    static.write_text("mmsi,length,width\n\n211000001,110,11.4\n")
    result = run(tmp_path, path, static_files=(static,))
    lines = result["tracks"]["source"].str.rsplit(":", n=1).str[1].astype(int)
    assert lines.tolist() == [*range(2, 12), 13, 14, 15, 16, 17, *range(19, 23)]
    assert result["bad_lines"]["first"][0]["line"] == 18
    assert result["inputs"][0]["skipped"]["blank"] == 1
    assert (result["tracks"]["length_m"] == 110).all()  # the static table behind a blank line
    # blank lines at the very end are counted without a second, line-by-line read
    ending = tmp_path / "ending.csv"
    ending.write_text("vessel_id,time,lat,lon,sog_ms\n" + "\n".join(rows[:10]) + "\n\n\n")
    monkeypatch.setattr(tabular, "_iter_csv_lines", None)  # no line-by-line read
    result = run(tmp_path, ending)
    assert result["inputs"][0]["skipped"]["blank"] == 2
    assert result["rows_out"] == 10


@pytest.mark.parametrize("name", ["demo_dma.csv", "positions.csv"])
def test_files_joined_with_their_headers_read_as_the_file_alone(tmp_path: Path, name: str) -> None:
    """``cat day1.csv day2.csv``: the second header is skipped and counted, not a bad line."""
    single = SAMPLE_AIS / name if name.startswith("demo") else positions_csv(tmp_path)
    text = single.read_text()
    joined = tmp_path / f"joined_{name}"
    joined.write_text(text + text)  # the same day twice: every report a duplicate
    alone, twice = run(tmp_path, single), run(tmp_path, joined)
    assert twice["inputs"][0]["skipped"]["repeated_header"] == 1
    assert twice["bad_lines"]["count"] == alone["bad_lines"]["count"] * 2
    assert twice["rows_in"] == 2 * alone["rows_in"]
    pd.testing.assert_frame_equal(
        twice["tracks"].drop(columns="source"), alone["tracks"].drop(columns="source")
    )


def test_a_partitioned_dataset_folder_is_read_whole(tmp_path: Path) -> None:
    """``archive/day=.../part.parquet`` as pandas, Spark and pyarrow write them, with markers."""
    plain = positions_csv(tmp_path)
    frame = pd.read_csv(plain).assign(day=lambda f: np.where(f.index < 15, "d1", "d2"))
    archive = tmp_path / "archive"
    frame.to_parquet(archive, partition_cols=["day"], index=False)
    (archive / "_SUCCESS").write_text("")  # Spark's marker
    (archive / "_temporary").mkdir()  # a writer's unfinished part, never read
    frame.to_parquet(archive / "_temporary" / "part.parquet", index=False)
    (archive / "day=d1" / ".part.crc").write_bytes(b"\x00\x01")
    got = run(tmp_path, archive)
    assert len(got["inputs"]) == 2
    assert [Path(i["path"]).parent.name for i in got["inputs"]] == ["day=d1", "day=d2"]
    expected = run(tmp_path, plain)["tracks"]
    pd.testing.assert_frame_equal(
        got["tracks"].drop(columns="source"), expected.drop(columns="source")
    )
