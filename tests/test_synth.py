"""Synthetic traffic and AIS: determinism, realism, truth, and the calibration round trip."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from ais_follow.events.core import extract_events
from ais_follow.events.job import DEFAULT_AXIS, DEFAULT_PROFILE
from ais_follow.ingest.job import ingest
from ais_follow.ingest.schema import KNOT_MS
from ais_follow.reward.fit import fit_lognormal, in_range
from ais_follow.river.axis import load_axis
from ais_follow.river.profile import load_profile
from ais_follow.synth.config import SynthConfig, TrafficConfig
from ais_follow.synth.job import score_extraction, synthesise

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
    intervals = ais[ais["vessel_id"].isin(class_a)].drop_duplicates().sort_values("time")
    gaps = intervals.groupby("vessel_id")["time"].diff().dt.total_seconds().dropna()
    assert gaps.quantile(0.05) >= 2.0
    assert 5.0 < gaps.median() < 9.0
    assert (fleet["to_bow_m"] != fleet["length_m"] / 2).mean() > 0.9  # antenna off centre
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


@pytest.mark.parametrize(
    ("mu", "sigma", "seed"),
    [(5.41, 1.06, 0), (4.8, 0.7, 2)],
)
def test_round_trip_recovers_the_time_gap_distribution(
    tmp_path: Path, mu: float, sigma: float, seed: int
) -> None:
    config = SynthConfig(
        traffic=TrafficConfig(hours=4, seed=seed, mu=mu, sigma=sigma, vessels_per_day=300)
    )
    synthesise(tmp_path, AXIS, PROFILE, config)
    ingest([tmp_path / "ais.parquet"], tmp_path / "tracks.parquet")
    samples, _, _ = extract_events(pd.read_parquet(tmp_path / "tracks.parquet"), AXIS, PROFILE)
    truth = pd.read_parquet(tmp_path / "truth.parquet")
    true_t = truth.loc[truth["following"], "time_gap_s"].to_numpy()
    true_fit = fit_lognormal(true_t[in_range(true_t, 1000.0)])
    ais_t = samples["time_gap_s"].to_numpy()
    ais_fit = fit_lognormal(ais_t[in_range(ais_t, 1000.0)])
    assert abs(ais_fit.mu - true_fit.mu) < 0.1
    assert abs(ais_fit.sigma - true_fit.sigma) < 0.1
    score = score_extraction(samples, truth)
    assert score["true_samples"] > 5000
    assert score["recall"] >= 0.90
    assert score["false_share"] < 0.05
