from collections import Counter

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ais_follow.errors import ConfigError
from ais_follow.ingest.cleaning import (
    SOG_NOT_AVAILABLE_MS,
    CleaningConfig,
    clean_rows,
    clean_tracks,
    distance_upper_bound_m,
    faster_than,
    fill_within_groups,
    haversine_m,
    implausible_jumps,
    out_of_order,
    track_order,
)
from ais_follow.ingest.readers.base import make_report_frame

T0 = pd.Timestamp("2024-05-01T08:00:00Z")


def frame(rows: list[dict]) -> pd.DataFrame:
    columns: dict = {}
    keys = sorted({k for r in rows for k in r})
    for key in keys:
        columns[key] = [r.get(key, np.nan) for r in rows]
    if "time" in columns:
        columns["time"] = pd.to_datetime(columns["time"], utc=True)
    for key in ("station", "record"):
        if key in columns:
            columns[key] = np.asarray(columns[key], dtype=object)
    columns.setdefault("line", np.arange(1, len(rows) + 1))
    return make_report_frame(columns, len(rows))


def track(n: int, vessel: str = "v1", step_s: float = 10.0, speed_ms: float = 4.0) -> list[dict]:
    """Reports of a vessel going north at ``speed_ms``."""
    dlat = speed_ms * step_s / 111_195.0
    return [
        {
            "vessel_id": vessel,
            "time": T0 + pd.Timedelta(seconds=i * step_s),
            "lat": 50.0 + i * dlat,
            "lon": 7.6,
            "sog_ms": speed_ms,
        }
        for i in range(n)
    ]


def run(rows: list[dict], config: CleaningConfig | None = None):
    config = config or CleaningConfig()
    dropped, altered = Counter(), Counter()
    positions, statics, rows_in = clean_rows(frame(rows), config, dropped, altered)
    out = clean_tracks(positions, statics, config, dropped, altered)
    assert rows_in == len(out) + sum(dropped.values())
    return out, dropped, altered


def test_sentinels_become_missing_and_each_row_is_counted_once() -> None:
    rows = track(5)
    rows[0]["sog_ms"] = SOG_NOT_AVAILABLE_MS
    rows[1]["cog_deg"] = 360.0
    rows[2]["heading_deg"] = 511.0
    rows[3]["lat"] = 91.0
    rows[4]["lon"] = 181.0
    out, dropped, altered = run(rows)
    assert np.isnan(out["sog_ms"].iloc[0])
    assert np.isnan(out["cog_deg"].iloc[1])
    assert np.isnan(out["heading_deg"].iloc[2])
    assert dropped == {"position_not_available": 2}
    # rows at lat 91 / lon 181 are dropped, and so counted as dropped only, never as altered
    assert altered == {
        "sog_not_available": 1,
        "cog_not_available": 1,
        "heading_not_available": 1,
    }


def test_out_of_range_values() -> None:
    rows = track(4)
    rows[0]["cog_deg"] = 400.0
    rows[1]["heading_deg"] = 360.0
    rows[2]["lat"] = 95.0
    rows[3]["lat"], rows[3]["lon"] = 0.0, 0.0
    out, dropped, altered = run(rows)
    assert dropped == {"position_out_of_range": 1, "position_zero": 1}
    assert altered == {"cog_out_of_range": 1, "heading_out_of_range": 1}
    assert len(out) == 2


def test_station_kinds_and_missing_id_or_time() -> None:
    rows = track(6)
    rows[0]["station"] = "base_station"
    rows[1]["station"] = "aid_to_navigation"
    rows[2]["station"] = "sar_aircraft"
    rows[3]["vessel_id"] = ""
    rows[4]["time"] = pd.NaT
    _, dropped, _ = run(rows)
    assert dropped == {
        "base_station": 1,
        "aid_to_navigation": 1,
        "sar_aircraft": 1,
        "no_vessel_id": 1,
        "no_time": 1,
    }


def test_time_window_and_bbox() -> None:
    rows = track(10)
    config = CleaningConfig(
        start=T0 + pd.Timedelta(seconds=20),
        end=T0 + pd.Timedelta(seconds=80),
        bbox=(7.0, 49.0, 8.0, 50.0 + 5 * 40 / 111_195.0 + 1e-7),
    )
    out, dropped, _ = run(rows, config)
    assert dropped == {"outside_time_window": 4, "outside_bbox": 2}  # t = 60 s, 70 s too far north
    assert len(out) == 4


def test_exact_duplicates_dropped_keeping_first_source() -> None:
    rows = track(3)
    rows.append(dict(rows[1]))
    out, dropped, _ = run(rows)
    assert dropped == {"duplicate": 1}
    assert list(out["line"]) == [1, 2, 3]


def test_out_of_order_reports_are_sorted_and_counted() -> None:
    rows = track(6)
    rows[1], rows[4] = rows[4], rows[1]  # input order: 0 4 2 3 1 5
    out, _, altered = run(rows)
    assert out["time"].is_monotonic_increasing
    # reports 2, 3 and 1 arrive after the later report 4
    assert altered["reordered"] == 3


def test_count_out_of_order_by_vessel() -> None:
    codes = np.array([0, 0, 0, 1, 1])
    seq_rank = np.array([2, 0, 1, 3, 4])  # vessel 0 got its first-timed report last
    assert out_of_order(codes, seq_rank).sum() == 1
    assert out_of_order(np.array([0, 1]), np.array([1, 0])).sum() == 0  # other vessel: fine


def test_spike_trailing_and_leading_jumps() -> None:
    rows = track(10)
    rows[4]["lat"] += 0.05  # a 5.5 km spike in the middle
    rows[9]["lat"] += 0.05  # the last report jumps away
    rows[0]["lat"] -= 0.05  # the first report is far from the rest
    out, dropped, _ = run(rows)
    assert dropped == {"implausible_jump": 3}
    assert sorted(out["line"]) == [2, 3, 4, 6, 7, 8, 9]


def test_sustained_displacement_is_kept() -> None:
    rows = track(10)
    for row in rows[5:]:
        row["lat"] += 0.05
    _, dropped, _ = run(rows)
    assert "implausible_jump" not in dropped


def test_jump_rule_per_vessel_and_switchable() -> None:
    rows = track(3, "a") + [dict(r, vessel_id="b", lat=r["lat"] + 1.0) for r in track(3)]
    _, dropped, _ = run(rows)
    assert "implausible_jump" not in dropped  # vessels do not jump into one another
    spiky = track(5)
    spiky[2]["lat"] += 0.1
    _, dropped, _ = run(spiky, CleaningConfig(check_jumps=False))
    assert "implausible_jump" not in dropped


def test_implausible_jumps_counts_same_second_as_one_second() -> None:
    codes = np.zeros(3, dtype=int)
    times = np.array([0, 0, 10], dtype=np.int64) * 1_000_000_000
    lat = np.array([50.0, 50.0001, 50.0002])  # 11 m in the same second: plausible
    assert not implausible_jumps(codes, times, lat, np.full(3, 7.0), 15.0).any()


def test_static_join_as_of_time_with_draught_changing_per_voyage() -> None:
    rows = track(6)
    statics = [
        {
            "vessel_id": "v1",
            "time": T0 + pd.Timedelta(seconds=15),
            "record": "static",
            "draught_m": 2.1,
            "length_m": 110,
        },
        {
            "vessel_id": "v1",
            "time": T0 + pd.Timedelta(seconds=35),
            "record": "static",
            "draught_m": 2.9,
        },
        {"vessel_id": "v2", "time": T0, "record": "static", "draught_m": 1.0},
    ]
    out, _, altered = run(rows + statics)
    assert len(out) == 6
    # t = 0, 10 precede the first static report: filled from it (counted); later ones as of time
    assert list(out["draught_m"]) == [2.1, 2.1, 2.1, 2.1, 2.9, 2.9]
    assert list(out["length_m"]) == [110.0] * 6
    assert altered["static_from_later_report"] == 2


def test_fill_within_groups_does_not_cross_vessels() -> None:
    values = np.array([np.nan, 1.0, np.nan, np.nan, 5.0, np.nan])
    group_start = np.array([0, 0, 0, 3, 3, 3])
    filled, backfilled = fill_within_groups(values, group_start)
    np.testing.assert_array_equal(filled, [1.0, 1.0, 1.0, 5.0, 5.0, 5.0])
    np.testing.assert_array_equal(backfilled, [True, False, False, True, False, False])
    lonely, _ = fill_within_groups(np.array([1.0, np.nan]), np.array([0, 1]))
    assert np.isnan(lonely[1])


def test_haversine_known_distance() -> None:
    # one degree of latitude on the mean Earth sphere
    assert haversine_m(np.array([50.0]), np.array([7.0]), np.array([51.0]), np.array([7.0]))[
        0
    ] == pytest.approx(111_195.0, rel=1e-4)


@settings(max_examples=200, deadline=None)
@given(
    lat=st.lists(st.floats(-90, 90), min_size=2, max_size=40),
    lon_seed=st.integers(0, 2**32 - 1),
    scale_deg=st.sampled_from([1e-5, 1e-3, 0.1, 10.0, 200.0]),
)
def test_the_distance_bound_is_an_upper_bound_and_the_jump_test_is_unchanged(
    lat: list[float], lon_seed: int, scale_deg: float
) -> None:
    """Steps of every size, across the antimeridian and near the poles."""
    rng = np.random.default_rng(lon_seed)
    lat_a = np.clip(np.asarray(lat) + rng.normal(0, scale_deg, len(lat)), -90, 90)
    lon_a = (179.99 + np.cumsum(rng.normal(0, scale_deg, len(lat))) + 180) % 360 - 180
    dist = haversine_m(lat_a[:-1], lon_a[:-1], lat_a[1:], lon_a[1:])
    bound = distance_upper_bound_m(lat_a[:-1], lon_a[:-1], lat_a[1:], lon_a[1:])
    assert (bound * (1 + 1e-9) + 1e-9 >= dist).all()
    dt_s = rng.uniform(1.0, 60.0, len(dist))
    for max_speed_ms in (1.0, 30.0, float(np.median(dist / dt_s))):  # one at the threshold
        np.testing.assert_array_equal(
            faster_than(lat_a, lon_a, dt_s, max_speed_ms), dist / dt_s > max_speed_ms
        )


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_speed_ms": 0.0},
        {"start": T0, "end": T0},
        {"bbox": (8.0, 49.0, 7.0, 50.0)},
        {"bbox": (7.0, 95.0, 8.0, 96.0)},
    ],
)
def test_config_validation(kwargs: dict) -> None:
    with pytest.raises(ConfigError):
        CleaningConfig(**kwargs)


report_row = st.fixed_dictionaries(
    {
        "vessel_id": st.sampled_from(["a", "b", "c", ""]),
        "time": st.integers(0, 600).map(lambda s: T0 + pd.Timedelta(seconds=s)),
        "lat": st.sampled_from([50.0, 50.001, 50.01, 91.0, 0.0, 95.0]),
        "lon": st.sampled_from([7.6, 7.601, 181.0, 0.0]),
        "sog_ms": st.sampled_from([0.0, 3.0, SOG_NOT_AVAILABLE_MS, -1.0]),
        "station": st.sampled_from(["mobile", "mobile", "base_station"]),
    }
)


@settings(max_examples=150, deadline=None)
@given(st.lists(report_row, min_size=0, max_size=40))
def test_every_row_is_accounted_for(rows: list[dict]) -> None:
    config = CleaningConfig(start=T0 + pd.Timedelta(seconds=30), bbox=(7.0, 49.0, 8.0, 50.005))
    if not rows:
        return
    rows = [*rows, dict(rows[0])]  # at least one duplicate candidate
    out, _, _ = run(rows, config)  # run() asserts rows_in == rows_out + dropped
    # nothing that a row rule should drop survives
    assert (out["vessel_id"].str.len() > 0).all()
    assert (out["station"] == "mobile").all()
    assert (out["time"] >= config.start).all()
    assert out["lat"].between(49.0, 50.005).all()
    assert out["lon"].between(7.0, 8.0).all()
    assert not (out["sog_ms"] < 0).any()
    assert not (np.abs(out["sog_ms"] - SOG_NOT_AVAILABLE_MS) < 1e-6).any()
    for _, times in out.groupby("vessel_id")["time"]:
        assert times.is_monotonic_increasing


@settings(max_examples=200)
@given(
    n=st.integers(0, 300),
    n_codes=st.sampled_from([1, 3, 70_000]),
    seed=st.integers(0, 2**32 - 1),
)
def test_the_track_order_is_the_lexsort_by_vessel_time_static_first_input(
    n: int, n_codes: int, seed: int
) -> None:
    """Ties in vessel and time, NaT times, and codes too wide for a 16-bit radix sort."""
    rng = np.random.default_rng(seed)
    codes = rng.integers(0, n_codes, n)
    time_ns = rng.integers(0, 5, n) * 10**9 + 1_700_000_000 * 10**9
    time_ns[rng.random(n) < 0.1] = np.iinfo(np.int64).min  # NaT
    is_static = rng.random(n) < 0.3
    expected = np.lexsort((np.arange(n), ~is_static, time_ns, codes))
    np.testing.assert_array_equal(track_order(codes, time_ns, is_static), expected)
