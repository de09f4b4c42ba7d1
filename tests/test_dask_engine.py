"""The Dask engine gives the same tracks, samples, events and counts as the pandas engine."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from aisfollow_cli.main import app
from typer.testing import CliRunner

from ais_follow.errors import ConfigError, InputError
from ais_follow.events.config import ExtractConfig
from ais_follow.events.job import run_extract
from ais_follow.events.windows import data_windows
from ais_follow.ingest.job import ingest
from ais_follow.scale.dask_engine import (
    DaskOptions,
    dask_client,
    extract_dask,
    ingest_dask,
)

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "sample_data" / "ais"
RAW = [DEMO / "demo_nmea.txt", DEMO / "demo_dma.csv"]
SYNTHETIC = ROOT / "sample_data" / "synthetic" / "ais.parquet"
KEY = ["vessel_id", "time", "source"]


@pytest.fixture(scope="module")
def client():
    with dask_client(DaskOptions(workers=2)) as c:
        yield c


def _sorted_tracks(path: Path) -> pd.DataFrame:
    return pd.read_parquet(path).sort_values(KEY).reset_index(drop=True)


def test_windows_are_aligned_and_merge_empty_stretches() -> None:
    hour = 3_600_000_000_000
    t_ns = np.array([5 * hour + 17, 7 * hour])
    assert data_windows(t_ns // (2 * hour), 2 * hour) == [
        (4 * hour, 6 * hour),
        (6 * hour, 8 * hour),
    ]
    assert data_windows(np.array([0]), hour) == [(0, hour)]
    # a report dated 1970 among 2024's: three windows, the empty stretch as one
    keys = np.array([0, 473_000, 473_001, 473_001])
    windows = data_windows(keys, hour)
    assert windows == [
        (0, hour),
        (hour, 473_000 * hour),
        (473_000 * hour, 473_001 * hour),
        (473_001 * hour, 473_002 * hour),
    ]


def test_options_are_validated() -> None:
    with pytest.raises(ConfigError, match="workers"):
        DaskOptions(workers=0)
    with pytest.raises(ConfigError, match="partition_hours"):
        DaskOptions(partition_hours=0)


def test_ingest_matches_the_pandas_engine(client, tmp_path: Path) -> None:
    pandas_report = ingest(RAW, tmp_path / "tracks.parquet")
    dask_report = ingest_dask(RAW, tmp_path / "tracks_dask", client)
    assert (tmp_path / "tracks_dask").is_dir()
    assert len(list((tmp_path / "tracks_dask").glob("part-*.parquet"))) >= 2
    pd.testing.assert_frame_equal(
        _sorted_tracks(tmp_path / "tracks.parquet"), _sorted_tracks(tmp_path / "tracks_dask")
    )
    a, b = pandas_report.as_dict(), dask_report.as_dict()
    for key in ("rows_in", "rows_out", "vessels_out", "dropped", "altered", "bad_lines", "inputs"):
        assert a[key] == b[key], key
    assert sum(a["dropped"].values()) > 0  # the demo files have defects to drop
    assert b["settings"]["engine"] == "dask"


def test_static_tables_and_geo_output_match_the_pandas_engine(client, tmp_path: Path) -> None:
    from ais_follow.ingest.config import IngestOptions

    static = tmp_path / "vessels.csv"
    positions = tmp_path / "positions.parquet"
    tracks = pd.read_parquet(SYNTHETIC)
    tracks.drop(columns=["length_m", "beam_m"]).to_parquet(positions)  # dynamic data only
    ids = sorted(tracks["vessel_id"].unique())[:20]
    rows = "\n".join(f"{v},{80 + i},{9 + i / 10:.1f}" for i, v in enumerate(ids))
    static.write_text("vessel_id,length,beam\n" + rows + "\n")
    options = IngestOptions(static_files=(static,), geo=True)
    pandas_report = ingest([positions], tmp_path / "t.parquet", options=options)
    dask_report = ingest_dask([positions], tmp_path / "t_dask", client, options=options)
    a, b = _sorted_tracks(tmp_path / "t.parquet"), _sorted_tracks(tmp_path / "t_dask")
    pd.testing.assert_frame_equal(a, b)
    assert "geometry" in a.columns
    joined = a[a["vessel_id"] == ids[3]]
    assert len(joined) > 0
    assert (joined["length_m"] == 83).all()
    assert a.loc[~a["vessel_id"].isin(ids), "length_m"].isna().all()
    assert pandas_report.as_dict()["inputs"] == dask_report.as_dict()["inputs"]
    assert pandas_report.altered == dask_report.altered


def test_ingest_replaces_an_earlier_result_whole(client, tmp_path: Path) -> None:
    out = tmp_path / "tracks"
    out.mkdir()
    (out / "part-99999.parquet").write_text("stale")
    ingest_dask(RAW[:1], out, client)
    assert not (out / "part-99999.parquet").exists()
    assert not list(tmp_path.glob(".tracks.*"))  # no scratch or old folder left behind


def test_extract_matches_the_pandas_engine_across_partition_edges(client, tmp_path: Path) -> None:
    ingest([SYNTHETIC], tmp_path / "tracks.parquet")
    expected = run_extract([tmp_path / "tracks.parquet"], tmp_path / "pandas.parquet")
    options = DaskOptions(partition_hours=0.5)
    got = extract_dask(
        [tmp_path / "tracks.parquet"], tmp_path / "dask.parquet", client, dask_options=options
    )
    # the test means something only if events run across partition edges
    edge_s = 1800
    start = expected.summary["start"].astype("int64") // 10**9
    end = expected.summary["end"].astype("int64") // 10**9
    assert ((start // edge_s) != (end // edge_s)).sum() > 10
    pd.testing.assert_frame_equal(expected.samples, got.samples)
    pd.testing.assert_frame_equal(expected.summary, got.summary)
    assert expected.counts.as_dict() == got.counts.as_dict()
    pd.testing.assert_frame_equal(
        pd.read_parquet(tmp_path / "pandas.parquet"), pd.read_parquet(tmp_path / "dask.parquet")
    )


def test_extract_of_raw_files_ingests_on_the_cluster(client, tmp_path: Path) -> None:
    expected = run_extract(RAW, tmp_path / "pandas.parquet")
    got = extract_dask(RAW, tmp_path / "dask.parquet", client, report_path=tmp_path / "r.json")
    pd.testing.assert_frame_equal(expected.samples, got.samples)
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["engine"]["name"] == "dask"
    assert report["ingest"]["dropped"] == expected.report["ingest"]["dropped"]
    assert report["ingest"]["output"] is expected.report["ingest"]["output"] is None


def test_a_bad_file_is_named_in_the_error_from_a_worker(client, tmp_path: Path) -> None:
    bad = tmp_path / "broken.csv"
    bad.write_text("this,is,not\nan,ais,file\n")
    with pytest.raises(InputError, match=r"broken\.csv"):
        ingest_dask([RAW[0], bad], tmp_path / "tracks", client)
    assert not (tmp_path / "tracks").exists()


def test_cli_refuses_workers_without_the_dask_engine(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["ingest", str(RAW[0]), "--out", str(tmp_path / "t.parquet"), "--workers", "2"]
    )
    assert result.exit_code != 0
    assert "--engine dask" in result.output


def test_counts_match_when_outages_span_window_edges(client, tmp_path: Path) -> None:
    ingest([SYNTHETIC], tmp_path / "tracks.parquet")
    tracks = pd.read_parquet(tmp_path / "tracks.parquet")
    edge = pd.Timestamp("2024-05-01T01:30:00Z")
    second = pd.Timedelta(seconds=1)
    span = tracks.groupby("vessel_id")["time"].agg(["min", "max"])
    # vessels on the river well before and after the edge, so the cuts are gaps inside
    around = span[(span["min"] < edge - 4500 * second) & (span["max"] > edge + 4500 * second)]
    busiest = (
        tracks.loc[tracks["vessel_id"].isin(around.index), "vessel_id"].value_counts().index[:2]
    )
    assert len(busiest) == 2
    # one vessel silent for 1000 s across a window edge, another across whole windows
    cut = (tracks["vessel_id"] == busiest[0]) & (abs(tracks["time"] - edge) < 500 * second)
    cut |= (tracks["vessel_id"] == busiest[1]) & (abs(tracks["time"] - edge) < 4000 * second)
    tracks[~cut].to_parquet(tmp_path / "gappy.parquet", index=False)
    expected = run_extract([tmp_path / "gappy.parquet"], tmp_path / "pandas.parquet")
    got = extract_dask(
        [tmp_path / "gappy.parquet"],
        tmp_path / "dask.parquet",
        client,
        dask_options=DaskOptions(partition_hours=0.5),
    )
    baseline = run_extract([tmp_path / "tracks.parquet"], tmp_path / "full.parquet")
    assert expected.counts.skipped_grid_steps > baseline.counts.skipped_grid_steps + 800
    assert expected.counts.as_dict() == got.counts.as_dict()
    pd.testing.assert_frame_equal(expected.samples, got.samples)


def test_obstacles_and_bridged_events_match_across_window_edges(client, tmp_path: Path) -> None:
    """Vessels in 400 s outages and without dimensions around window edges (#18)."""
    ingest([SYNTHETIC], tmp_path / "tracks.parquet")
    tracks = pd.read_parquet(tmp_path / "tracks.parquet")
    busiest = tracks["vessel_id"].value_counts().index
    second = pd.Timedelta(seconds=1)
    edges = pd.date_range("2024-05-01T00:15:00Z", periods=10, freq="15min")
    cut = pd.Series(False, index=tracks.index)
    for k, edge in enumerate(edges):  # a bridged outage across each edge, each its own vessel
        vessel = tracks["vessel_id"] == busiest[k]
        cut |= vessel & (abs(tracks["time"] - edge + (k % 3 - 1) * 100 * second) < 200 * second)
    gappy = tracks[~cut].copy()
    hidden = gappy["vessel_id"].isin(busiest[10:13])  # three vessels send no dimensions
    columns = ["to_bow_m", "to_stern_m", "to_port_m", "to_starboard_m", "length_m", "beam_m"]
    gappy.loc[hidden, columns] = float("nan")
    gappy.to_parquet(tmp_path / "gappy.parquet", index=False)
    config = ExtractConfig(event_bridge_s=600.0)
    expected = run_extract([tmp_path / "gappy.parquet"], tmp_path / "pandas.parquet", config=config)
    got = extract_dask(
        [tmp_path / "gappy.parquet"],
        tmp_path / "dask.parquet",
        client,
        config=config,
        dask_options=DaskOptions(partition_hours=0.25),
    )
    dropped, flagged = expected.counts.dropped, expected.counts.flagged
    assert dropped["follower_in_report_gap"] > 100
    assert flagged["leader_in_report_gap"] > 0  # kept, flagged (the default)
    assert flagged["leader_hull_assumed"] > 0
    assert expected.samples["leader_hull_assumed"].sum() == flagged["leader_hull_assumed"]
    # events bridged across a dropout and a window edge
    start = expected.summary["start"].astype("int64") // 10**9
    end = expected.summary["end"].astype("int64") // 10**9
    spans = (start // 900) != (end // 900)
    bridged = expected.summary["duration_s"] > (expected.summary["n_samples"] - 1) * 10.0
    assert (spans & bridged).sum() > 5
    assert expected.counts.as_dict() == got.counts.as_dict()
    pd.testing.assert_frame_equal(expected.samples, got.samples)
    pd.testing.assert_frame_equal(expected.summary, got.summary)


def test_the_pandas_engine_in_windows_equals_one_piece(tmp_path: Path) -> None:
    """Windows of 15 minutes, with outages and bridged events across their edges (#22)."""
    from ais_follow.events.core import EXTRACT_COLUMNS, extract_events, finish_events
    from ais_follow.events.job import load_tracks, resolve_river
    from ais_follow.events.windows import detect_in_windows

    ingest([SYNTHETIC], tmp_path / "tracks.parquet")
    tracks = pd.read_parquet(tmp_path / "tracks.parquet")
    loaded, _ = load_tracks([tmp_path / "tracks.parquet"])
    assert tuple(loaded.columns) == EXTRACT_COLUMNS  # source, heading, ... left unread
    pd.testing.assert_frame_equal(loaded, tracks[list(EXTRACT_COLUMNS)])
    axis, profile, *_ = resolve_river(None, None)
    config = ExtractConfig(event_bridge_s=600.0)
    whole_samples, whole_summary, whole = extract_events(tracks, axis, profile, config)
    # the windows see only the columns extraction reads, as run_extract gives them
    used = tracks[list(EXTRACT_COLUMNS)]
    pieces, counts = detect_in_windows(used, axis, profile, config, window_hours=0.25)
    samples, summary, counts = finish_events(pieces, counts, config)
    start = whole_summary["start"].astype("int64") // 10**9
    end = whole_summary["end"].astype("int64") // 10**9
    assert ((start // 900) != (end // 900)).sum() > 10  # events across window edges
    assert whole.dropped["follower_in_report_gap"] > 0  # bridged outages on the way
    assert counts.as_dict() == whole.as_dict()
    pd.testing.assert_frame_equal(samples, whole_samples)
    pd.testing.assert_frame_equal(summary, whole_summary)
    # a report without time is counted once, in no window
    broken = tracks.copy()
    broken.loc[broken.index[:3], "time"] = pd.NaT
    _, counts = detect_in_windows(broken, axis, profile, config, window_hours=0.25)
    assert counts.reports_dropped["report_without_time"] == 3
    assert counts.reports_in == len(tracks)
