"""Hand-built geometric cases with known answers for following-event extraction."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyproj
import pytest
import shapely

from ais_follow.errors import ConfigError
from ais_follow.events.core import (
    ExtractConfig,
    extract_events,
    find_leaders,
    grid_steps_inside,
    hull_extents,
    label_events,
    resample,
)
from ais_follow.events.gaps import median_interval_s, sparse_settings
from ais_follow.ingest.schema import TRACK_COLUMN_NAMES
from ais_follow.river.axis import RiverAxis
from ais_follow.river.profile import profile_from_table

UTM32 = pyproj.CRS.from_epsg(25832)
T0 = pd.Timestamp("2024-05-01T08:00:00Z")
X0, Y0 = 400_000.0, 5_540_000.0


def straight_axis(km_start: float = 500.0, length_m: float = 30_000.0) -> RiverAxis:
    """An axis running due north (downstream) from (X0, Y0)."""
    line = shapely.LineString([(X0, Y0), (X0, Y0 + length_m)])
    return RiverAxis(
        line, UTM32, np.array([0.0, length_m]), np.array([km_start, km_start + length_m / 1000])
    )


def curved_axis(radius_m: float = 5_000.0) -> RiverAxis:
    """A half circle of radius ``radius_m``, counter-clockwise, km growing along it."""
    angle = np.linspace(-np.pi / 2, np.pi / 2, 2001)
    coords = np.column_stack([X0 + radius_m * np.cos(angle), Y0 + radius_m * np.sin(angle)])
    line = shapely.LineString(coords)
    return RiverAxis(line, UTM32, np.array([0.0, line.length]), np.array([0.0, line.length / 1000]))


def uniform_profile(stream_ms: float = 0.0) -> object:
    return profile_from_table(
        pd.DataFrame(
            {
                "km": [0.0, 1000.0],
                "depth_m": [5.0, 5.0],
                "width_m": [300.0, 300.0],
                "stream_ms": [stream_ms, stream_ms],
            }
        )
    )


def vessel(
    axis: RiverAxis,
    vessel_id: str,
    km0: float,
    speed_ms: float,
    offset_m: float = 0.0,
    duration_s: float = 600.0,
    step_s: float = 5.0,
    dims: tuple = (80.0, 30.0, 6.0, 5.0),
    length_m: float = 110.0,
    beam_m: float = 11.0,
    skip: tuple[float, float] | None = None,
) -> pd.DataFrame:
    """Reports of a vessel at constant speed over ground (m/s, positive downstream)."""
    t = np.arange(0.0, duration_s + 1e-9, step_s)
    if skip is not None:
        t = t[(t < skip[0]) | (t > skip[1])]
    km = km0 + speed_ms * t / 1000.0
    x, y = axis.xy_at(km, offset_m)
    lon, lat = axis.to_lonlat(x, y)
    bearing = axis.bearing_at(km)
    cog = (bearing + (0.0 if speed_ms >= 0 else 180.0)) % 360.0
    frame = pd.DataFrame(
        {
            "vessel_id": vessel_id,
            "time": T0 + pd.to_timedelta(t, unit="s"),
            "lat": lat,
            "lon": lon,
            "sog_ms": abs(speed_ms),
            "cog_deg": cog,
            "heading_deg": cog,
            "to_bow_m": dims[0],
            "to_stern_m": dims[1],
            "to_port_m": dims[2],
            "to_starboard_m": dims[3],
            "length_m": length_m,
            "beam_m": beam_m,
            "draught_m": 2.5,
            "ship_type": 79,
            "eri_ship_type": np.nan,
            "source": "test",
        }
    )
    return frame[list(TRACK_COLUMN_NAMES)]


def run(axis, *vessels, stream_ms=0.0, **config):
    tracks = pd.concat(vessels, ignore_index=True)
    return extract_events(tracks, axis, uniform_profile(stream_ms), ExtractConfig(**config))


def test_straight_axis_downstream_gap_and_time_gap() -> None:
    axis = straight_axis()
    leader = vessel(axis, "L", 501.0, 3.0)
    follower = vessel(axis, "F", 500.5, 3.0)
    samples, summary, counts = run(axis, leader, follower, stream_ms=1.0)
    assert set(samples["follower_id"]) == {"F"}
    assert set(samples["leader_id"]) == {"L"}
    assert (samples["direction"] == "downstream").all()
    # antenna 500 m apart; follower bow 80 m ahead of its antenna, leader stern 30 m behind
    np.testing.assert_allclose(samples["gap_m"], 500.0 - 80.0 - 30.0, atol=1e-3)
    np.testing.assert_allclose(samples["follower_speed_through_water_ms"], 2.0, atol=1e-9)
    np.testing.assert_allclose(samples["time_gap_s"], 390.0 / 2.0, atol=1e-3)
    np.testing.assert_allclose(samples["lateral_overlap_m"], 11.0, atol=1e-6)
    assert counts.events == len(summary) == 1
    assert summary["n_samples"].iloc[0] == len(samples)


def test_upstream_against_the_stream() -> None:
    axis = straight_axis()
    leader = vessel(axis, "L", 505.0, -3.0)
    follower = vessel(axis, "F", 505.6, -3.0)
    samples, _, _ = run(axis, leader, follower, stream_ms=1.5)
    assert (samples["direction"] == "upstream").all()
    assert set(samples["follower_id"]) == {"F"}
    np.testing.assert_allclose(samples["gap_m"], 600.0 - 110.0, atol=1e-3)
    # going upstream the stream adds to the speed through the water
    np.testing.assert_allclose(samples["follower_speed_through_water_ms"], 4.5, atol=1e-9)
    np.testing.assert_allclose(samples["time_gap_s"], 490.0 / 4.5, atol=1e-3)


def test_no_lateral_overlap_no_event() -> None:
    axis = straight_axis()
    samples, _, counts = run(
        axis, vessel(axis, "L", 501.0, 3.0, offset_m=40.0), vessel(axis, "F", 500.5, 3.0)
    )
    assert samples.empty
    assert counts.dropped["no_leader_with_lateral_overlap"] > 0


def test_overtaken_side_by_side_is_not_the_leader() -> None:
    axis = straight_axis()
    alongside = vessel(axis, "S", 500.7, 3.0, offset_m=-40.0)  # nearest ahead, other lane
    leader = vessel(axis, "L", 501.2, 3.0)
    follower = vessel(axis, "F", 500.5, 3.0)
    samples, _, _ = run(axis, alongside, leader, follower)
    assert set(samples.loc[samples["follower_id"] == "F", "leader_id"]) == {"L"}


def test_antenna_off_centre_changes_gap_and_overlap() -> None:
    axis = straight_axis()
    # leader antenna near its bow (A 10, B 100); follower antenna near its stern (A 100, B 10)
    leader = vessel(axis, "L", 501.0, 3.0, dims=(10.0, 100.0, 1.0, 10.0))
    follower = vessel(axis, "F", 500.5, 3.0, offset_m=8.0, dims=(100.0, 10.0, 10.0, 1.0))
    samples, _, _ = run(axis, leader, follower)
    np.testing.assert_allclose(samples["gap_m"], 500.0 - 100.0 - 100.0, atol=1e-3)
    # downstream, starboard is +offset: leader spans [-1, 10], follower [8 - 10, 8 + 1] = [-2, 9]
    np.testing.assert_allclose(samples["lateral_overlap_m"], 10.0, atol=1e-6)


def test_missing_dimensions_fall_back_or_drop() -> None:
    axis = straight_axis()
    nan4 = (np.nan,) * 4
    leader = vessel(axis, "L", 501.0, 3.0, dims=nan4)  # length/beam known: centred, flagged
    follower = vessel(axis, "F", 500.5, 3.0)
    samples, _, counts = run(axis, leader, follower)
    assert samples["antenna_assumed"].all()
    assert samples["beam_assumed"].all()
    np.testing.assert_allclose(samples["gap_m"], 500.0 - 80.0 - 55.0, atol=1e-3)
    unknown = vessel(axis, "U", 501.0, 3.0, dims=nan4, length_m=np.nan)
    samples, _, counts = run(axis, unknown, vessel(axis, "F", 500.5, 3.0))
    assert counts.dropped["no_length"] > 0  # U, as a follower
    assert samples["leader_hull_assumed"].all()  # F behind U's assumed hull, flagged
    samples, _, counts = run(axis, unknown, vessel(axis, "F", 500.5, 3.0), uncertain_leaders="drop")
    assert samples.empty
    assert counts.dropped["leader_hull_assumed"] > 0


def test_speed_difference_threshold() -> None:
    axis = straight_axis()
    samples, _, counts = run(axis, vessel(axis, "L", 501.0, 3.0), vessel(axis, "F", 500.5, 3.25))
    assert samples.empty
    assert counts.dropped["speed_difference_above_max"] > 0
    samples, _, _ = run(axis, vessel(axis, "L", 501.0, 3.0), vessel(axis, "F", 500.5, 3.15))
    assert not samples.empty


def test_long_report_gap_is_not_measured_and_splits_the_event() -> None:
    axis = straight_axis()
    leader = vessel(axis, "L", 501.0, 3.0, duration_s=900.0)
    follower = vessel(axis, "F", 500.5, 3.0, duration_s=900.0, skip=(300.0, 420.0))
    samples, summary, counts = run(axis, leader, follower, event_bridge_s=10.0)
    times = (samples["time"] - T0).dt.total_seconds()
    assert not ((times > 300) & (times < 420)).any()
    # bridged for the leader search (an obstacle), not measured: grid samples, dropped
    assert counts.skipped_grid_steps == 0
    assert counts.dropped["follower_in_report_gap"] == len(np.arange(300.0, 421.0, 10.0))
    assert len(summary) == 2
    # beyond max_obstacle_gap_s the vessel is absent: skipped steps, no grid samples
    _, summary, counts = run(axis, leader, follower, event_bridge_s=10.0, max_obstacle_gap_s=100.0)
    assert counts.skipped_grid_steps == len(np.arange(300.0, 421.0, 10.0))
    assert counts.dropped["follower_in_report_gap"] == 0
    assert len(summary) == 2
    # the default hysteresis bridges the dropout: one event
    _, summary, _ = run(axis, leader, follower, event_bridge_s=300.0)
    assert len(summary) == 1
    # a gap within the bound (50 s) is interpolated and keeps one event
    short = vessel(axis, "F", 500.5, 3.0, duration_s=900.0, skip=(300.0, 350.0))
    samples, summary, _ = run(axis, leader, short, event_bridge_s=10.0)
    assert len(summary) == 1


def test_curved_axis_gap_along_the_river() -> None:
    axis = curved_axis(radius_m=2_000.0)
    leader = vessel(axis, "L", 1.0, 3.0)
    follower = vessel(axis, "F", 0.4, 3.0)
    samples, _, _ = run(axis, leader, follower)
    # along the arc, not the chord
    np.testing.assert_allclose(samples["gap_m"], 600.0 - 110.0, atol=0.5)
    np.testing.assert_allclose(samples["time_gap_s"], 490.0 / 3.0, atol=0.2)


def test_km_and_time_window() -> None:
    axis = straight_axis()
    leader, follower = vessel(axis, "L", 501.0, 3.0), vessel(axis, "F", 500.5, 3.0)
    samples, _, counts = run(axis, leader, follower, from_km=501.0)
    assert not samples.empty
    assert (samples["km"] >= 501.0).all()
    assert counts.dropped["outside_km_range"] > 0
    end = T0 + pd.Timedelta(seconds=200)
    samples, _, _ = run(axis, leader, follower, end=end)
    assert not samples.empty
    assert (samples["time"] < end).all()


def test_resample_interpolates_on_multiples_of_the_grid() -> None:
    codes = np.array([0, 0, 0, 1, 1])
    t = np.array([3.0, 13.0, 100.0, 0.0, 10.0])
    values = {"v": np.array([0.0, 10.0, 20.0, 5.0, 6.0])}
    g_codes, g_t, g, long_gaps, in_gap = resample(codes, t, values, grid_s=10.0, max_gap_s=60.0)
    np.testing.assert_array_equal(g_t, [10.0, 100.0, 0.0, 10.0])  # 100 s: an exact report
    np.testing.assert_array_equal(g_codes, [0, 0, 1, 1])
    np.testing.assert_allclose(g["v"], [7.0, 20.0, 5.0, 6.0])
    np.testing.assert_array_equal(long_gaps, [[13.0, 100.0]])  # the 87 s gap
    assert not in_gap.any()
    assert grid_steps_inside(long_gaps, 10.0) == len(np.arange(20.0, 100.0, 10.0))
    assert grid_steps_inside(long_gaps, 10.0, (30.0, 60.0)) == 3  # 30, 40, 50


def test_resample_bridges_long_gaps_up_to_the_obstacle_bound() -> None:
    codes = np.array([0, 0, 0, 0])
    t = np.array([0.0, 10.0, 100.0, 1200.0])  # 90 s: bridged, 1100 s: absent
    values = {"v": np.array([0.0, 10.0, 100.0, 1200.0])}
    _, g_t, g, absent, in_gap = resample(codes, t, values, 10.0, 60.0, max_obstacle_gap_s=900.0)
    np.testing.assert_array_equal(g_t, np.r_[np.arange(0.0, 101.0, 10.0), 1200.0])
    np.testing.assert_allclose(g["v"], g_t)  # interpolated inside the bridged gap
    np.testing.assert_array_equal(in_gap, (g_t > 10.0) & (g_t < 100.0))
    np.testing.assert_array_equal(absent, [[100.0, 1200.0]])


def test_an_outlier_time_costs_no_memory() -> None:
    """A report dated 1970 among 2024's: the grid follows reported time, not the span."""
    t = np.r_[0.0, 1.7e9 + np.arange(0.0, 600.0, 10.0)]
    codes = np.zeros(len(t), dtype=np.int64)
    values = {"v": np.arange(len(t), dtype=float)}
    _, g_t, g, long_gaps, _ = resample(codes, t, values, grid_s=10.0, max_gap_s=60.0)
    assert len(g_t) == 1 + 60  # the lone report and the minute of 2024
    assert grid_steps_inside(long_gaps, 10.0) == 1.7e8 - 1
    np.testing.assert_allclose(g["v"][1:], values["v"][1:])


def test_hull_extents_by_direction() -> None:
    one = np.array([1.0])
    down = hull_extents(
        np.array([1]), one * 100, one * 0, one * 80, one * 30, one * 2, one * 9, one * 110, one * 11
    )
    up = hull_extents(
        np.array([-1]),
        one * 100,
        one * 0,
        one * 80,
        one * 30,
        one * 2,
        one * 9,
        one * 110,
        one * 11,
    )
    assert (down["bow_m"][0], down["stern_m"][0]) == (180.0, 70.0)
    assert (up["bow_m"][0], up["stern_m"][0]) == (20.0, 130.0)
    assert (down["left_m"][0], down["right_m"][0]) == (-2.0, 9.0)
    assert (up["left_m"][0], up["right_m"][0]) == (-9.0, 2.0)


def test_find_leaders_nearest_overlapping_ahead_per_time_and_direction() -> None:
    time_key = np.array([0, 0, 0, 0, 1])
    direction = np.array([1, 1, 1, -1, 1])
    progress = np.array([0.0, 100.0, 200.0, 150.0, 300.0])
    left = np.array([0.0, 20.0, 0.0, 0.0, 0.0])
    right = np.array([10.0, 30.0, 10.0, 10.0, 10.0])
    leader, overlap = find_leaders(time_key, direction, progress, left, right, lookahead=4)
    # 0 skips 1 (no overlap) and takes 2; 3 goes upstream with nobody ahead; 4 is alone
    np.testing.assert_array_equal(leader, [2, -1, -1, -1, -1])
    assert overlap[0] == 10.0


def test_label_events_bridges_dropouts_up_to_the_bound() -> None:
    follower = np.array([0, 0, 0, 0, 1])
    leader = np.array([1, 1, 1, 1, 0])
    t = np.array([0.0, 10.0, 30.0, 60.0, 0.0])
    np.testing.assert_array_equal(label_events(follower, leader, t, 10.0), [0, 0, 1, 2, 3])
    np.testing.assert_array_equal(label_events(follower, leader, t, 20.0), [0, 0, 0, 1, 2])
    np.testing.assert_array_equal(label_events(follower, leader, t, 30.0), [0, 0, 0, 0, 1])


def test_label_events_never_bridges_a_time_with_another_leader() -> None:
    """0 follows 1, then 2 for one step, then 1 again: three episodes, whatever the bridge."""
    follower = np.array([0, 0, 0, 0])
    leader = np.array([1, 1, 2, 1])
    t = np.array([0.0, 10.0, 20.0, 30.0])
    ids = label_events(follower, leader, t, 600.0)
    assert len(set(ids)) == 3
    assert ids[0] == ids[1] != ids[3]


@pytest.mark.parametrize("kwargs", [{"grid_s": 0}, {"lookahead": 0}, {"from_km": 5, "to_km": 4}])
def test_config_validation(kwargs: dict) -> None:
    with pytest.raises(ConfigError):
        ExtractConfig(**kwargs)


NO_DIMENSIONS = {"dims": (np.nan,) * 4, "length_m": np.nan, "beam_m": np.nan}


def three_upstream(b_options: dict) -> tuple[RiverAxis, list[pd.DataFrame]]:
    """A, B, C upstream at km 577, 300 m bow to stern apart (antennas 410 m: A 80, B 30)."""
    axis = straight_axis(km_start=570.0)
    a = vessel(axis, "A", 577.0, -3.0, duration_s=900.0)
    b = vessel(axis, "B", 577.41, -3.0, duration_s=900.0, **b_options)
    c = vessel(axis, "C", 577.82, -3.0, duration_s=900.0)
    return axis, [a, b, c]


def pairs(samples: pd.DataFrame) -> set[tuple[str, str]]:
    return set(zip(samples["follower_id"], samples["leader_id"], strict=True))


def test_hidden_leader_clean_ais_c_follows_b_at_300_m() -> None:
    axis, vessels = three_upstream({})
    samples, _, _ = run(axis, *vessels)
    assert pairs(samples) == {("C", "B"), ("B", "A")}
    np.testing.assert_allclose(samples["gap_m"], 300.0, atol=1e-3)


def test_hidden_leader_without_dimensions_never_pairs_c_with_a() -> None:
    axis, vessels = three_upstream(NO_DIMENSIONS)
    samples, _, counts = run(axis, *vessels, uncertain_leaders="drop")
    assert ("C", "A") not in pairs(samples)
    assert samples.empty  # B cannot be measured, and C's leader is uncertain
    assert counts.dropped["leader_hull_assumed"] > 0
    assert counts.dropped["no_length"] > 0  # B itself, as a follower


def test_hidden_leader_in_a_six_minute_outage_never_pairs_c_with_a() -> None:
    axis, vessels = three_upstream({"skip": (300.0, 660.0)})
    samples, _, counts = run(axis, *vessels, uncertain_leaders="drop")
    assert ("C", "A") not in pairs(samples)
    times = (samples["time"] - T0).dt.total_seconds()
    in_outage = (times > 300.0) & (times < 660.0)
    assert not in_outage.any()
    assert pairs(samples) == {("C", "B"), ("B", "A")}  # before and after the outage
    inside = len(np.arange(300.0, 661.0, 10.0))
    assert counts.dropped["follower_in_report_gap"] == inside  # B as a follower
    assert counts.dropped["leader_in_report_gap"] == inside  # C behind B
    # with the obstacle bridge off, B is absent in the outage and C follows A: the old error
    samples, _, _ = run(axis, *vessels, max_obstacle_gap_s=0.0, uncertain_leaders="drop")
    assert ("C", "A") in pairs(samples)


def test_a_ship_type_sets_the_assumed_hull() -> None:
    """C's bow 50 m behind B's antenna: an assumed 110 m cargo hull overlaps it, 12 m not."""
    axis = straight_axis(km_start=570.0)
    b = vessel(axis, "B", 577.0, -3.0, **NO_DIMENSIONS)
    c = vessel(axis, "C", 577.13, -3.0)  # antenna 130 m behind, bow 80 m ahead of it
    _, _, cargo = run(axis, b, c, uncertain_leaders="drop")
    _, _, pleasure = run(axis, b.assign(ship_type=37), c, uncertain_leaders="drop")
    n_c = cargo.grid_samples - cargo.dropped["no_length"]
    assert cargo.dropped["hulls_overlap_longitudinally"] == n_c > 0
    assert pleasure.dropped["leader_hull_assumed"] == n_c


def sparse(frame: pd.DataFrame, every_s: float, phase_s: float) -> pd.DataFrame:
    """One report every ``every_s`` seconds from ``phase_s`` on."""
    t = (frame["time"] - T0).dt.total_seconds()
    return frame.loc[np.isclose((t - phase_s) % every_s, 0.0)]


def test_sparse_reports_along_a_bend_follow_the_river_not_the_chord() -> None:
    """Reports 5 minutes apart on a 2 km bend: a straight chord would lie 50 m inside it."""
    axis = curved_axis(radius_m=2_000.0)
    leader = sparse(vessel(axis, "L", 1.0, 3.0, duration_s=1500.0), 300.0, 0.0)
    follower = sparse(vessel(axis, "F", 0.4, 3.0, duration_s=1500.0), 300.0, 150.0)
    settings = sparse_settings(300.0)
    samples, summary, counts = run(axis, leader, follower, **settings)
    assert counts.dropped["follower_in_report_gap"] == 0  # every 300 s interval is measured
    assert len(samples) == len(np.arange(150.0, 1351.0, 10.0))  # every follower step
    np.testing.assert_allclose(samples["gap_m"], 600.0 - 110.0, atol=1.0)
    np.testing.assert_allclose(samples["lateral_overlap_m"], 11.0, atol=0.5)
    assert len(summary) == 1
    assert median_interval_s(counts.report_intervals) == 300.0


def test_sparse_settings_scale_with_the_interval() -> None:
    assert sparse_settings(6.0) == {
        "max_interp_gap_s": 60.0,
        "max_obstacle_gap_s": 900.0,
        "event_bridge_s": 300.0,
    }
    assert sparse_settings(600.0) == {
        "max_interp_gap_s": 1500.0,
        "max_obstacle_gap_s": 3000.0,
        "event_bridge_s": 3000.0,
    }
    ExtractConfig(**sparse_settings(900.0))  # valid settings


def test_sparse_tracks_warn_with_the_settings_that_work(tmp_path) -> None:
    from ais_follow.errors import AisFollowWarning
    from ais_follow.events.job import check_reporting

    axis = curved_axis(radius_m=2_000.0)
    tracks = [
        sparse(vessel(axis, v, km, 3.0, duration_s=3000.0), 300.0, 0.0)
        for v, km in (("L", 1.0), ("F", 0.4))
    ]
    _, _, counts = run(axis, *tracks)
    with pytest.warns(
        AisFollowWarning, match=r"median report interval is 300 s.*--max-interp-gap 780"
    ):
        check_reporting(counts, ExtractConfig(), ["tracks.parquet"])
    _, _, dense = run(axis, vessel(axis, "L", 1.0, 3.0))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_reporting(dense, ExtractConfig(), ["tracks.parquet"])


def test_uncertain_leaders_can_be_kept_flagged() -> None:
    """By default (keep), C follows B in the outage and without B's dimensions, flagged."""
    axis, vessels = three_upstream({"skip": (300.0, 660.0)})
    samples, _, counts = run(axis, *vessels)
    assert ("C", "A") not in pairs(samples)
    behind_b = samples[(samples["follower_id"] == "C") & samples["leader_in_report_gap"]]
    seconds = (behind_b["time"] - T0).dt.total_seconds()
    assert len(behind_b) == len(np.arange(300.0, 661.0, 10.0))
    assert seconds.between(300.0, 660.0).all()
    np.testing.assert_allclose(behind_b["gap_m"], 300.0, atol=1.0)  # B interpolated exactly
    assert counts.flagged["leader_in_report_gap"] == len(behind_b)
    assert counts.dropped["leader_in_report_gap"] == 0
    axis, vessels = three_upstream(NO_DIMENSIONS)
    samples, _, counts = run(axis, *vessels)
    assert pairs(samples) == {("C", "B")}
    assert samples["leader_hull_assumed"].all()
    # B's assumed 110 m hull is centred on its antenna: its stern 55 m behind, not 30 m
    np.testing.assert_allclose(samples["gap_m"], 300.0 + 30.0 - 55.0, atol=1e-3)
    with pytest.raises(ConfigError, match="uncertain_leaders"):
        ExtractConfig(uncertain_leaders="maybe")
