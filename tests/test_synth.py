"""Synthetic traffic and AIS: determinism, realism, truth, and the calibration round trip."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ais_follow.events.core import extract_events
from ais_follow.events.job import DEFAULT_AXIS, DEFAULT_PROFILE
from ais_follow.ingest.job import ingest
from ais_follow.ingest.schema import KNOT_MS
from ais_follow.reward.fit import fit_capped_lognormal, fit_lognormal, in_range, sample_bounds
from ais_follow.river.axis import load_axis
from ais_follow.river.profile import load_profile
from ais_follow.synth.config import AisRealism, SynthConfig, TrafficConfig
from ais_follow.synth.job import _report_times, gps_bias_m, score_extraction, synthesise
from ais_follow.synth.leaders import leaders_at_once, leaders_by_time
from ais_follow.synth.traffic import (
    ALONGSIDE_MARGIN_M,
    MIN_SAFE_GAP_M,
    SIDE_CLEARANCE_M,
    _cuts_in,
)

AXIS = load_axis(DEFAULT_AXIS)
PROFILE = load_profile(DEFAULT_PROFILE)


@pytest.fixture(scope="module")
def small(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("synth")
    config = SynthConfig(
        traffic=TrafficConfig(hours=1.5, seed=3, vessels_per_day=300), formats=("parquet", "nmea")
    )
    synthesise(out, AXIS, PROFILE, config)
    return out


def test_deterministic_for_a_seed(small: Path, tmp_path: Path) -> None:
    config = SynthConfig(traffic=TrafficConfig(hours=1.5, seed=3, vessels_per_day=300))
    synthesise(tmp_path, AXIS, PROFILE, config)
    for name in ("ais.parquet", "truth.parquet", "vessels.parquet"):
        pd.testing.assert_frame_equal(
            pd.read_parquet(small / name), pd.read_parquet(tmp_path / name)
        )


def test_ais_looks_like_inland_ais(small: Path) -> None:
    ais = pd.read_parquet(small / "ais.parquet")
    fleet = pd.read_parquet(small / "vessels.parquet")
    assert not ais["vessel_id"].isin(["211000001"]).any()
    assert ais["vessel_id"].str.startswith("1000").all()  # anonymised: MID 100 does not exist
    sog_kn = ais["sog_ms"] / KNOT_MS
    np.testing.assert_allclose(sog_kn, np.round(sog_kn, 1), atol=1e-9)  # 0.1 kn resolution
    assert (np.isclose(sog_kn, 102.3)).sum() > 0  # some 'not available'
    assert (ais["heading_deg"] == 511).sum() > 0
    assert ais.duplicated().sum() > 0  # a few receptions twice
    class_a = fleet.loc[fleet["ais_class"] == "A", "vessel_id"]
    reports = ais[ais["vessel_id"].isin(class_a)].drop_duplicates(["vessel_id", "time"])
    reports = reports.sort_values(["vessel_id", "time"])
    gaps = reports.groupby("vessel_id")["time"].diff().dt.total_seconds()
    speed = reports["sog_ms"].where(reports["sog_ms"] < 50)  # not the 102.3 kn sentinel
    assert gaps.quantile(0.05) >= 2.0
    # Class A reports by speed: 6 s from 1.5 m/s, 3 s from 3.5 m/s, 2 s from 5.5 m/s
    assert gaps[speed.between(2.0, 3.3)].median() == pytest.approx(6.0, abs=1.0)
    assert gaps[speed.between(3.8, 5.2)].median() == pytest.approx(3.0, abs=1.0)
    class_b = ais[~ais["vessel_id"].isin(class_a)].drop_duplicates(["vessel_id", "time"])
    b_gaps = class_b.sort_values("time").groupby("vessel_id")["time"].diff().dt.total_seconds()
    assert b_gaps.median() == pytest.approx(30.0, abs=2.0)
    assert (fleet["to_bow_m"] != fleet["length_m"] / 2).mean() > 0.9  # antenna off centre
    assert (fleet["to_bow_m"] > fleet["length_m"] / 2).mean() > 0.6  # mostly aft
    assert fleet["length_m"].between(12, 190).all()
    cargo = fleet[fleet["kind"] == "cargo"]
    assert cargo["length_m"].between(80, 135).all()
    assert cargo["beam_m"].between(9.5, 17.7).all()
    assert fleet["draught_m"].between(0.8, 3.5).all()


def test_steady_following_keeps_the_drawn_time_gap(small: Path) -> None:
    truth = pd.read_parquet(small / "truth.parquet")
    steady = truth[truth["following"] & (truth["speed_diff_ms"].abs() < 0.02)]
    relative = (steady["time_gap_s"] - steady["drawn_time_gap_s"]) / steady["drawn_time_gap_s"]
    assert len(steady) > 500
    assert relative.abs().median() < 0.1


def test_nmea_and_parquet_ingest_alike(small: Path, tmp_path: Path) -> None:
    from_parquet = ingest([small / "ais.parquet"], tmp_path / "a.parquet")
    from_nmea = ingest([small / "ais.nmea"], tmp_path / "b.parquet")
    assert from_nmea.rows_out == from_parquet.rows_out
    assert from_nmea.bad_lines["count"] == 0
    a = pd.read_parquet(tmp_path / "a.parquet").drop(columns="source")
    b = pd.read_parquet(tmp_path / "b.parquet").drop(columns="source")
    np.testing.assert_allclose(a["lat"], b["lat"], atol=2e-6)  # NMEA: 1/10000 minute
    np.testing.assert_allclose(a["sog_ms"], b["sog_ms"], atol=1e-9, equal_nan=True)
    for name in ("to_bow_m", "to_stern_m", "to_port_m", "to_starboard_m", "draught_m"):
        np.testing.assert_allclose(a[name], b[name], err_msg=name)  # static via type 5 / 24 / 8


LAWS = ((5.41, 1.06), (4.8, 0.7), (5.8, 0.8))
SEEDS = range(5)
BED_HOURS = 6.0


@pytest.fixture(scope="module")
def test_bed(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Five seeds of each of three laws, 6 h each: truth, fleet and extracted samples.

    The syntheses run on every core (spawned processes: the library's own function, so
    nothing of this module is pickled); ingest and extraction follow here, in order.
    """
    out, pending = {}, {}
    with ProcessPoolExecutor(mp_context=multiprocessing.get_context("spawn")) as pool:
        for mu, sigma in LAWS:
            for seed in SEEDS:
                folder = tmp_path_factory.mktemp(f"bed_{mu}_{sigma}_{seed}")
                traffic = TrafficConfig(hours=BED_HOURS, seed=seed, mu=mu, sigma=sigma)
                config = SynthConfig(traffic=traffic)
                pending[(mu, sigma, seed)] = (
                    folder,
                    pool.submit(synthesise, folder, AXIS, PROFILE, config),
                )
        for key, (folder, synthesis) in pending.items():
            synthesis.result()
            ingest([folder / "ais.parquet"], folder / "tracks.parquet")
            samples, _, _ = extract_events(
                pd.read_parquet(folder / "tracks.parquet"), AXIS, PROFILE
            )
            out[key] = {
                "truth": pd.read_parquet(folder / "truth.parquet"),
                "fleet": pd.read_parquet(folder / "vessels.parquet"),
                "samples": samples,
            }
    return out


def test_no_overlapping_hulls_and_no_crawling(test_bed: dict) -> None:
    for key, bed in test_bed.items():
        truth = bed["truth"]
        behind = truth[truth["leader_id"].notna()]
        assert behind["gap_m"].min() > 0.5 * MIN_SAFE_GAP_M, key  # the emergency brake's gap
        assert (behind["gap_m"] < 20.0).sum() == 0, key
        # opposing traffic keeps to its own side of the axis: hulls never meet head on
        beam = truth["vessel_id"].map(bed["fleet"].set_index("vessel_id")["beam_m"])
        side = np.where(truth["direction"] == "downstream", -1.0, 1.0)  # lane_offset_m < 0
        inner_edge = side * truth["offset_m"] - beam / 2
        assert inner_edge.min() >= SIDE_CLEARANCE_M - 1e-6, key


def test_deliberate_followers_realise_the_drawn_law(test_bed: dict) -> None:
    """One value per deliberate following episode (its median time gap), pooled over seeds."""
    for mu, sigma in LAWS:
        realised, drawn = [], []
        for seed in SEEDS:
            truth = test_bed[(mu, sigma, seed)]["truth"]
            steady = truth[truth["deliberate"] & (truth["time_gap_s"] > 0)]
            episodes = steady.groupby(["vessel_id", "leader_id"]).agg(
                time_gap_s=("time_gap_s", "median"), drawn_s=("drawn_time_gap_s", "first")
            )
            realised.append(episodes["time_gap_s"].to_numpy())
            drawn.append(episodes["drawn_s"].to_numpy())
        fit = fit_lognormal(np.concatenate(realised))
        assert fit.n_samples > 150
        assert abs(fit.mu - mu) <= 0.1, (mu, sigma, fit)
        assert abs(fit.sigma - sigma) <= 0.1, (mu, sigma, fit)
        own = fit_lognormal(np.concatenate(drawn))  # the same vessels' drawn time gaps
        assert abs(fit.mu - own.mu) <= 0.02
        assert abs(fit.sigma - own.sigma) <= 0.02


def test_the_truth_has_two_flags_of_following(test_bed: dict) -> None:
    truth = test_bed[(5.41, 1.06, 0)]["truth"]
    physical, deliberate = truth["following"], truth["deliberate"]
    assert (physical & ~deliberate).sum() > 100  # e.g. free vessels at a similar speed
    assert (deliberate & ~physical).sum() > 100  # e.g. |dv| above 0.2 m/s while adjusting
    assert (physical & deliberate).sum() > 0.5 * deliberate.sum()
    assert truth.loc[physical, "gap_m"].between(0, 3000).all()
    assert (truth.loc[physical, "speed_diff_ms"].abs() < 0.2).all()


def capped_fit(time_gap_s: np.ndarray, cap_s: np.ndarray) -> object:
    keep = in_range(time_gap_s, 1000.0)
    t = time_gap_s[keep]
    return fit_capped_lognormal(t, sample_bounds(t, cap_s[keep], 1000.0))


def test_extraction_against_the_physical_truth(test_bed: dict) -> None:
    """Scores over 5 seeds and 3 laws at the default realism (figures in docs/synth.md)."""
    true_samples, matched, found = 0, 0, 0
    for key, bed in test_bed.items():
        truth, samples = bed["truth"], bed["samples"]
        score = score_extraction(samples, truth)
        true_samples += score["true_samples"]
        matched += score["matched"]
        found += score["extracted_samples"]
        assert score["recall"] >= 0.82, key
        assert 1 - score["false_share"] >= 0.92, key
        physical = truth[truth["following"]]
        truth_fit = capped_fit(
            physical["time_gap_s"].to_numpy(),
            3000.0 / physical["speed_through_water_ms"].to_numpy(),
        )
        fit = capped_fit(samples["time_gap_s"].to_numpy(), samples["time_gap_cap_s"].to_numpy())
        assert abs(fit.mu - truth_fit.mu) <= 0.1, key
        assert abs(fit.sigma - truth_fit.sigma) <= 0.1, key
    assert matched / true_samples >= 0.88
    assert matched / found >= 0.95


def test_realism_rates_over_the_test_bed(test_bed: dict) -> None:
    fleets = pd.concat([bed["fleet"] for bed in test_bed.values()], ignore_index=True)
    assert 0.005 <= (~fleets["sends_dimensions"]).mean() <= 0.03  # 1.5 % by default
    assert 0.7 <= (fleets["to_bow_m"] > 0.55 * fleets["length_m"] - 1).mean() <= 0.9


def test_vessels_without_dimensions_send_none(small: Path) -> None:
    fleet = pd.read_parquet(small / "vessels.parquet")
    ais = pd.read_parquet(small / "ais.parquet")
    silent = fleet.loc[~fleet["sends_dimensions"], "vessel_id"]
    sent = ais[ais["vessel_id"].isin(silent)]
    assert sent[["length_m", "beam_m", "to_bow_m", "to_stern_m"]].isna().all().all()
    loud = ais[~ais["vessel_id"].isin(silent)]
    assert loud["length_m"].notna().all()


def test_outages_of_five_to_fifteen_minutes_at_the_stated_rate() -> None:
    realism = AisRealism(outages_per_vessel_day=24.0, drop_share=0.0)  # one an hour
    states = pd.DataFrame(
        {
            "vessel": np.repeat(np.arange(20), 36_000),
            "t_s": np.tile(np.arange(36_000.0), 20),
            "speed_ms": 4.0,
        }
    )
    fleet = pd.DataFrame({"ais_class": ["A"] * 20})
    codes, times = _report_times(fleet, states, realism, np.random.default_rng(0))
    gaps = np.diff(times)[np.diff(codes) == 0]
    long = gaps[gaps > 60.0]
    assert 20 * 10 * 0.6 <= len(long) <= 20 * 10 * 1.4  # 10 h each: about 10 outages
    assert long.min() >= 300.0 - 10
    assert np.median(long) == pytest.approx(600.0, abs=100.0)  # uniform in 5 to 15 minutes
    assert np.mean(long <= 900.0 + 10) > 0.8  # longer ones: outages that overlap
    assert np.median(gaps) == pytest.approx(3.0, abs=0.5)  # 4 m/s: every 3 s


def test_gps_error_is_correlated_over_minutes() -> None:
    realism = AisRealism(gps_bias_m=2.5, gps_bias_tau_s=120.0)
    states = pd.DataFrame({"vessel": np.repeat([0, 1], 200_000), "t_s": np.tile(np.arange(2e5), 2)})
    bias_x, bias_y = gps_bias_m(states, realism, np.random.default_rng(1))
    assert np.std(bias_x) == pytest.approx(2.5, rel=0.1)
    first = bias_y[:200_000]
    lag = 60
    correlation = np.corrcoef(first[:-lag], first[lag:])[0, 1]
    assert correlation == pytest.approx(np.exp(-60 / 120), abs=0.06)


def test_the_leader_logic_is_independent_of_the_detector() -> None:
    """No synth module imports the extraction's code; its leaders match a plain loop."""
    import ast

    for path in Path(__file__).resolve().parents[1].joinpath("ais_follow", "synth").glob("*.py"):
        tree = ast.parse(path.read_text())
        modules = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        assert "ais_follow.events.core" not in modules, path.name
    rng = np.random.default_rng(5)
    n = 400
    time_key = rng.integers(0, 20, n)
    direction = rng.choice([-1, 1], n)
    centre = rng.uniform(0, 5000, n)
    length = rng.uniform(20, 130, n)
    offset = rng.normal(0, 20, n)
    left, right = offset - 5.0, offset + 5.0
    leader, gap = leaders_by_time(time_key, direction, centre, length, left, right)
    for i in range(n):
        ahead = [
            j
            for j in range(n)
            if time_key[j] == time_key[i]
            and direction[j] == direction[i]
            and direction[i] * (centre[j] - centre[i]) > 0
            and min(right[i], right[j]) - max(left[i], left[j]) > 0
        ]
        if not ahead:
            assert leader[i] == -1
            continue
        nearest = min(ahead, key=lambda j: abs(centre[j] - centre[i]))
        assert leader[i] == nearest
        assert gap[i] == pytest.approx(
            abs(centre[nearest] - centre[i]) - (length[i] + length[nearest]) / 2
        )
    # the traffic model's one-instant path gives each time step's leaders as the grouped one
    for key in np.unique(time_key):
        rows = np.flatnonzero(time_key == key)
        local, local_gap = leaders_at_once(
            direction[rows], centre[rows], length[rows], left[rows], right[rows]
        )
        np.testing.assert_array_equal(np.where(local >= 0, rows[local], -1), leader[rows])
        np.testing.assert_array_equal(local_gap, gap[rows])


def test_a_lateral_move_waits_exactly_where_it_would_swing_into_a_hull_alongside() -> None:
    rng = np.random.default_rng(11)
    waited = 0
    for _ in range(200):
        n = int(rng.integers(1, 9))
        centre = rng.uniform(0, 400, n)
        length, beam = rng.uniform(40, 135, n), rng.uniform(6, 12, n)
        # side by side, a fraction of a step's move apart or overlapping already
        spacing = (beam[:-1] + beam[1:]) / 2 + rng.uniform(-0.5, 0.8, n - 1)
        offset = rng.permutation(np.concatenate([[0.0], np.cumsum(spacing)]) - 30.0)
        drift = np.where(rng.random(n) < 0.5, rng.choice([-0.3, 0.3], n), 0.0)
        waits = _cuts_in(centre, offset, drift, length, beam)
        for i in range(n):  # the rule, written out for one hull against every other
            expected = False
            for j in range(n):
                if i == j or drift[i] == 0:
                    continue
                longitudinal = min(centre[i] + length[i] / 2, centre[j] + length[j] / 2) - max(
                    centre[i] - length[i] / 2, centre[j] - length[j] / 2
                )
                after = min(offset[i] + drift[i] + beam[i] / 2, offset[j] + drift[j] + beam[j] / 2)
                after -= max(offset[i] + drift[i] - beam[i] / 2, offset[j] + drift[j] - beam[j] / 2)
                before = min(offset[i] + beam[i] / 2, offset[j] + beam[j] / 2) - max(
                    offset[i] - beam[i] / 2, offset[j] - beam[j] / 2
                )
                if longitudinal > -ALONGSIDE_MARGIN_M and after > 0 and not before > 0:
                    expected = True
            assert waits[i] == expected
            waited += expected
    assert waited > 10  # the draws reach the rule, so the equality means something
