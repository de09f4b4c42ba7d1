"""Checked extraction inputs (#18 point 5): the profile belongs to its axis, the km window and
the tracks lie on the axis, and every count adds up in its own unit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ais_follow.errors import AisFollowWarning, ConfigError, InputError
from ais_follow.events.config import ExtractConfig
from ais_follow.events.job import run_extract
from ais_follow.ingest.job import ingest
from ais_follow.resources import SAMPLE_AXIS, bundled

ROOT = Path(__file__).resolve().parents[1]
SYNTHETIC = ROOT / "sample_data" / "synthetic" / "ais.parquet"


@pytest.fixture(scope="module")
def tracks(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("tracks") / "tracks.parquet"
    ingest([SYNTHETIC], path)
    frame = pd.read_parquet(path)
    frame[frame["time"] < frame["time"].min() + pd.Timedelta("1h")].to_parquet(path)
    return path


def own_axis(tmp_path: Path) -> Path:
    """The bundled axis, copied: the same river under another name (an own axis)."""
    copy = tmp_path / "my_axis.geojson"
    copy.write_bytes(bundled(SAMPLE_AXIS).read_bytes())
    return copy


def test_an_own_axis_needs_its_own_profile_or_flat(tracks: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"my_axis\.geojson: an own river axis needs its own"):
        run_extract([tracks], tmp_path / "e.parquet", axis_path=own_axis(tmp_path))
    flat = run_extract(
        [tracks], tmp_path / "flat.parquet", axis_path=own_axis(tmp_path), profile_path="flat"
    )
    assert (flat.samples["stream_ms"] == 0).all()
    through_water = flat.samples["follower_speed_through_water_ms"]
    np.testing.assert_allclose(through_water, flat.samples["follower_speed_ms"])
    assert flat.report["profile"] == "flat"
    default = run_extract([tracks], tmp_path / "default.parquet")  # bundled axis: its profile
    assert (default.samples["stream_ms"] != 0).any()


def test_a_km_window_outside_the_axis_is_an_error(tracks: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="lies outside the axis"):
        run_extract([tracks], tmp_path / "e.parquet", config=ExtractConfig(from_km=900.0))
    with pytest.raises(ConfigError, match="lies outside the axis"):
        run_extract([tracks], tmp_path / "e.parquet", config=ExtractConfig(to_km=10.0))


def test_tracks_off_the_axis_warn_or_stop(tracks: Path, tmp_path: Path) -> None:
    frame = pd.read_parquet(tracks)
    swapped = frame.assign(lat=frame["lon"], lon=frame["lat"])  # lat/lon swapped
    swapped.to_parquet(tmp_path / "swapped.parquet")
    with pytest.raises(InputError, match=r"100\.0% of the grid positions lie off the axis"):
        run_extract([tmp_path / "swapped.parquet"], tmp_path / "e.parquet")
    vessels = frame["vessel_id"].unique()
    moved = frame["vessel_id"].isin(vessels[: int(len(vessels) * 0.8)])
    half = frame.copy()
    half.loc[moved, "lat"] += 1.0  # most vessels 110 km north of the river
    half.to_parquet(tmp_path / "half.parquet")
    with pytest.warns(AisFollowWarning, match="of the grid positions lie off the axis"):
        run_extract([tmp_path / "half.parquet"], tmp_path / "e.parquet")


def test_every_count_adds_up_in_its_own_unit(tracks: Path, tmp_path: Path) -> None:
    frame = pd.read_parquet(tracks)
    frame.loc[frame.index[3], "time"] = pd.NaT
    frame.loc[frame.index[4], "time"] = pd.Timestamp("1970-01-02", tz="UTC")  # a huge gap
    frame.loc[frame.index[5], ["lat", "lon"]] = np.nan
    frame.to_parquet(tmp_path / "odd.parquet")
    result = run_extract(
        [tmp_path / "odd.parquet"], tmp_path / "e.parquet", report_path=tmp_path / "r.json"
    )
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["grid_samples"] == sum(report["dropped"].values()) + len(result.samples)
    assert report["reports_dropped"]["report_without_time"] == 1
    assert report["reports_dropped"]["report_without_position"] == 1
    assert report["skipped_grid_steps"] > 1e8  # the 54 years in one vessel's gap, apart
    assert "grid_step_in_long_report_gap" not in report["dropped"]
