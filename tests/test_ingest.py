import json
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest
from aisfollow_cli.main import app
from typer.testing import CliRunner

from ais_follow.errors import ConfigError
from ais_follow.ingest import job
from ais_follow.ingest.config import IngestOptions
from ais_follow.ingest.job import ingest
from ais_follow.ingest.schema import TRACK_SCHEMA
from tests.conftest import SAMPLE_AIS

DEMO = [SAMPLE_AIS / "demo_nmea.txt", SAMPLE_AIS / "demo_dma.csv"]


def sorted_tracks(path: Path) -> pd.DataFrame:
    frame = pd.read_parquet(path)
    return frame.sort_values(["vessel_id", "time", "source"]).reset_index(drop=True)


def test_demo_ingest_report_adds_up(tmp_path: Path) -> None:
    report = ingest(DEMO, tmp_path / "t.parquet", report_path=tmp_path / "r.json")
    saved = json.loads((tmp_path / "r.json").read_text())
    assert saved == json.loads(json.dumps(report.as_dict()))
    assert saved["rows_in"] == saved["rows_out"] + sum(saved["dropped"].values())
    assert saved["rows_out"] == pq.read_metadata(tmp_path / "t.parquet").num_rows
    assert pq.read_schema(tmp_path / "t.parquet").equals(TRACK_SCHEMA)
    # the demo files carry one defect of each kind (see sample_data/make_demo_ais.py)
    for reason in ("base_station", "duplicate", "implausible_jump", "position_not_available"):
        assert saved["dropped"][reason] >= 1, reason
    for reason in ("reordered", "sog_not_available", "heading_not_available"):
        assert saved["altered"][reason] >= 1, reason
    assert saved["bad_lines"]["count"] == 5
    tracks = pd.read_parquet(tmp_path / "t.parquet")
    assert tracks["time"].dt.tz is not None
    assert tracks.groupby("vessel_id")["time"].is_monotonic_increasing.all()
    assert tracks["source"].str.match(r"^.+demo_(nmea\.txt|dma\.csv):\d+$").all()


def test_spilled_buckets_give_the_same_result_as_memory(tmp_path: Path) -> None:
    memory = ingest(DEMO, tmp_path / "memory.parquet")
    spilled = ingest(DEMO, tmp_path / "spilled.parquet", options=IngestOptions(bucket_reports=300))
    assert pq.ParquetFile(tmp_path / "spilled.parquet").num_row_groups > 1
    assert memory.dropped == spilled.dropped
    assert memory.altered == spilled.altered
    pd.testing.assert_frame_equal(
        sorted_tracks(tmp_path / "memory.parquet"), sorted_tracks(tmp_path / "spilled.parquet")
    )
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # scratch removed


def test_memory_split_into_thread_buckets_gives_the_same_tracks(tmp_path: Path) -> None:
    one = ingest(DEMO, tmp_path / "one.parquet", options=IngestOptions(bucket_threads=1))
    options = IngestOptions(split_reports=1, bucket_threads=3)
    assert job.bucket_plan([Path(p) for p in DEMO], options) == (3, False)
    split = ingest(DEMO, tmp_path / "split.parquet", options=options)
    assert pq.ParquetFile(tmp_path / "split.parquet").num_row_groups == 3
    assert one.as_dict() | {"output": None} == split.as_dict() | {"output": None}
    pd.testing.assert_frame_equal(
        sorted_tracks(tmp_path / "one.parquet"), sorted_tracks(tmp_path / "split.parquet")
    )
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # nothing spilled
    # below the threshold, or with one thread, the input stays one bucket
    assert job.bucket_plan([Path(p) for p in DEMO], IngestOptions()) == (1, False)
    with pytest.raises(ConfigError, match="split_reports"):
        IngestOptions(split_reports=0)


def test_buckets_cleaned_in_threads_write_what_one_thread_writes(tmp_path: Path) -> None:
    runs = {}
    for threads in (1, 3):
        out = tmp_path / f"threads{threads}.parquet"
        options = IngestOptions(bucket_reports=300, bucket_threads=threads)
        runs[threads] = (ingest(DEMO, out, options=options), pq.read_table(out))
    (one, one_table), (three, three_table) = runs[1], runs[3]
    assert pq.ParquetFile(tmp_path / "threads3.parquet").num_row_groups > 3
    assert one.as_dict() | {"output": None} == three.as_dict() | {"output": None}
    assert one_table.to_pandas().equals(three_table.to_pandas())  # same rows, same order
    with pytest.raises(ConfigError, match="bucket_threads"):
        IngestOptions(bucket_threads=0)


def test_failed_run_leaves_no_output(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    out = tmp_path / "out" / "t.parquet"
    with pytest.raises(Exception, match="missing required column"):
        ingest([DEMO[0], bad], out, report_path=tmp_path / "out" / "r.json")
    assert not out.exists()
    assert not (tmp_path / "out" / "r.json").exists()
    assert [p.name for p in out.parent.iterdir()] == []


def test_existing_output_survives_a_failed_run(tmp_path: Path) -> None:
    out = tmp_path / "t.parquet"
    ingest([DEMO[1]], out)
    before = out.read_bytes()
    with pytest.raises(Exception, match="no such file"):
        ingest([tmp_path / "missing.nmea"], out)
    assert out.read_bytes() == before


def test_folder_input_expands(tmp_path: Path) -> None:
    report = ingest([SAMPLE_AIS], tmp_path / "t.parquet")
    assert len(report.inputs) == 2


runner = CliRunner()


def test_cli_help_has_an_example() -> None:
    result = runner.invoke(app, ["ingest", "--help"])
    assert result.exit_code == 0
    assert "aisfollow ingest" in result.output
    assert "--assume-time" in result.output


def test_cli_ingest_and_errors(tmp_path: Path) -> None:
    ok = runner.invoke(
        app,
        [
            "ingest",
            *map(str, DEMO),
            "--out",
            str(tmp_path / "t.parquet"),
            "--report",
            str(tmp_path / "r.json"),
        ],
    )
    assert ok.exit_code == 0, ok.output
    assert "Cleaning report" in ok.output
    quiet = runner.invoke(
        app, ["ingest", str(DEMO[1]), "-o", str(tmp_path / "q.parquet"), "--quiet"]
    )
    assert quiet.exit_code == 0
    assert quiet.output == ""
    missing = runner.invoke(
        app, ["ingest", str(tmp_path / "nope.csv"), "-o", str(tmp_path / "x.parquet")]
    )
    assert missing.exit_code == 2
    assert "nope.csv: no such file" in missing.output
    bad_bbox = runner.invoke(
        app, ["ingest", str(DEMO[1]), "-o", str(tmp_path / "x.parquet"), "--bbox", "1,2,3"]
    )
    assert bad_bbox.exit_code == 2
    assert "W,S,E,N" in bad_bbox.output
    window = runner.invoke(
        app,
        [
            "ingest",
            str(DEMO[1]),
            "-o",
            str(tmp_path / "w.parquet"),
            "--start",
            "2024-05-01T08:10:00",
            "-q",
        ],
    )
    assert window.exit_code == 0
    assert pd.read_parquet(tmp_path / "w.parquet")["time"].min() >= pd.Timestamp(
        "2024-05-01T08:10:00Z"
    )


def test_cli_extract_on_demo_writes_samples_summary_and_report(tmp_path: Path) -> None:
    tracks = tmp_path / "tracks.parquet"
    ingest(DEMO, tracks)
    result = runner.invoke(
        app,
        [
            "extract",
            str(tracks),
            "-o",
            str(tmp_path / "events.parquet"),
            "--summary",
            str(tmp_path / "events.csv"),
            "--report",
            str(tmp_path / "extract.json"),
        ],
    )
    assert result.exit_code == 0, result.output
    samples = pd.read_parquet(tmp_path / "events.parquet")
    summary = pd.read_csv(tmp_path / "events.csv")
    report = json.loads((tmp_path / "extract.json").read_text())
    # the demo's two downstream vessels 700 m apart at 4.2 and 4.1 m/s follow each other
    assert set(zip(samples["follower_id"], samples["leader_id"], strict=True)) == {
        ("211000001", "211000002")
    }
    assert report["following_samples"] == len(samples) == summary["n_samples"].sum()
    assert report["events"] == len(summary) >= 1
    assert report["ingest"] is None  # a tracks file is read as it is
    assert (samples["time_gap_s"] > 0).all()
    raw_out = ["-o", str(tmp_path / "raw.csv"), "--report", str(tmp_path / "raw.json"), "-q"]
    raw = runner.invoke(app, ["extract", *map(str, DEMO), *raw_out])
    assert raw.exit_code == 0, raw.output
    assert len(pd.read_csv(tmp_path / "raw.csv")) == len(samples)  # raw AIS is ingested first
    raw_report = json.loads((tmp_path / "raw.json").read_text())
    assert raw_report["ingest"]["rows_out"] > 0
    assert raw_report["ingest"]["output"] is None  # its scratch tracks are gone: none named
    bad = runner.invoke(
        app,
        [
            "extract",
            str(tracks),
            "-o",
            str(tmp_path / "x.parquet"),
            "--axis",
            str(tmp_path / "no.geojson"),
        ],
    )
    assert bad.exit_code == 2
    assert "no.geojson: no such file" in bad.output
    assert not (tmp_path / "x.parquet").exists()


def test_spilled_frames_read_back_with_their_dtypes_and_order(tmp_path: Path) -> None:
    from ais_follow.spill import SPILL_SUFFIX, read_spill, write_spill

    frame = pd.DataFrame(
        {
            "vessel_id": pd.array(["211", None, "b\u00e9"], dtype="str"),
            "time": pd.to_datetime([3, 1, 2], unit="s", utc=True),
            "sog_ms": [1.5, float("nan"), -0.0],
            "station": pd.Categorical(["mobile", "base_station", "mobile"]),
            "ship_type": pd.array([70, None, 80], dtype="Int16"),
        },
        index=[7, 3, 5],  # not written: parts are concatenated by position
    )
    parts = [tmp_path / f"a{SPILL_SUFFIX}", tmp_path / f"b{SPILL_SUFFIX}"]
    write_spill(frame.iloc[:2], parts[0])
    write_spill(frame.iloc[2:], parts[1])
    back = read_spill(parts)
    pd.testing.assert_frame_equal(back, frame.reset_index(drop=True))
    assert str(back["time"].dt.tz) == "UTC"
    pd.testing.assert_frame_equal(read_spill(parts[1]), frame.iloc[2:].reset_index(drop=True))


def test_spilled_parts_of_different_dtypes_combine_as_pandas_does(tmp_path: Path) -> None:
    from ais_follow.spill import read_spill, write_spill

    whole = pd.DataFrame({"ship_type": [70, 80]}, dtype="int16")
    gappy = pd.DataFrame({"ship_type": [float("nan"), 80.0]})
    write_spill(whole, tmp_path / "a.arrow")
    write_spill(gappy, tmp_path / "b.arrow")
    back = read_spill([tmp_path / "a.arrow", tmp_path / "b.arrow"])
    pd.testing.assert_frame_equal(back, pd.concat([whole, gappy], ignore_index=True))


def test_time_format_reads_slash_dates_and_the_error_says_how(tmp_path: Path) -> None:
    times = pd.date_range("2024-05-03 08:00:00", periods=30, freq="10s")  # day 3 of month 5
    frame = pd.DataFrame(
        {
            "mmsi": ["211000001"] * 30,
            "lat": 50.1 + 1e-5 * pd.RangeIndex(30),
            "lon": 7.6,
            "sog": 4.0,
        }
    )
    iso = tmp_path / "iso.csv"
    frame.assign(timestamp=times.strftime("%Y-%m-%dT%H:%M:%S")).to_csv(iso, index=False)
    expected = pd.read_parquet(_ingested(iso, tmp_path)).drop(columns="source")
    layouts = {
        "day_first.csv": ("%d/%m/%Y %H:%M:%S", None),
        "us.csv": ("%m/%d/%Y %I:%M:%S %p", None),
        "us.parquet": ("%m/%d/%Y %I:%M:%S %p", None),
        # the option replaces a column map's own format
        "mapped.csv": ("%d/%m/%Y %H:%M:%S", 'time = "%m/%d/%Y %H:%M:%S"'),
    }
    for name, (time_format, map_units) in layouts.items():
        path = tmp_path / name
        table = frame.assign(timestamp=times.strftime(time_format))
        if name.endswith(".parquet"):
            table.to_parquet(path, index=False)
        else:
            table.to_csv(path, index=False)
        args = ["ingest", str(path), "-o", str(tmp_path / f"{name}.parquet"), "-q"]
        if map_units:
            columns = tmp_path / "map.toml"
            columns.write_text(
                '[columns]\nvessel_id = "mmsi"\ntime = "timestamp"\nlat = "lat"\nlon = "lon"\n'
                f'sog = "sog"\n[units]\n{map_units}\n'
            )
            args += ["--columns", str(columns)]
        if not map_units:  # without the format: refused, saying how to read them
            refused = runner.invoke(app, args)
            assert refused.exit_code != 0
            assert "unparseable time" in refused.output
            assert "--time-format" in refused.output
        result = runner.invoke(app, [*args, "--time-format", time_format])
        assert result.exit_code == 0, result.output
        got = pd.read_parquet(tmp_path / f"{name}.parquet").drop(columns="source")
        pd.testing.assert_frame_equal(got, expected)
    with pytest.raises(ConfigError, match=r"time_format = 'dd/mm/yyyy'.*strptime"):
        IngestOptions(time_format="dd/mm/yyyy")


def _ingested(path: Path, tmp_path: Path) -> Path:
    out = tmp_path / f"{path.stem}_tracks.parquet"
    ingest([path], out)
    return out
