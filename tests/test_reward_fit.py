"""Time-gap fits: recovery of known parameters, truncation, bootstrap, the fit-reward job."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from aisfollow_cli.main import app
from scipy import stats
from typer.testing import CliRunner

from ais_follow.errors import ConfigError, InputError
from ais_follow.reward.config import FitOptions, load_time_gap_law
from ais_follow.reward.fit import (
    FitError,
    bootstrap_ci,
    fit_capped_lognormal,
    fit_lognormal,
    fit_truncated_lognormal,
    goodness_of_fit,
    sample_bounds,
)
from ais_follow.reward.job import fit_reward


def events_table(mu: float, sigma: float, n_events: int = 600, seed: int = 0) -> pd.DataFrame:
    """Events whose time gap is drawn per event from a lognormal, with small in-event noise."""
    rng = np.random.default_rng(seed)
    rows = []
    for event, t in enumerate(rng.lognormal(mu, sigma, n_events)):
        k = int(rng.integers(5, 30))
        rows.append(
            pd.DataFrame(
                {
                    "event_id": event,
                    "time_gap_s": t * np.exp(rng.normal(0, 0.02, k)),
                    "direction": "upstream" if event % 2 else "downstream",
                    "follower_length_m": 80.0 + (event % 60),
                }
            )
        )
    return pd.concat(rows, ignore_index=True)


def test_plain_fit_is_the_mle_and_matches_scipy() -> None:
    t = np.random.default_rng(1).lognormal(5.41, 1.06, 5000)
    fit = fit_lognormal(t)
    shape, loc, scale = stats.lognorm.fit(t, floc=0)
    assert loc == 0
    assert fit.sigma == pytest.approx(shape, rel=1e-4)
    assert fit.mu == pytest.approx(math.log(scale), abs=1e-4)
    assert fit.mu == pytest.approx(5.41, abs=0.05)
    assert fit.sigma == pytest.approx(1.06, abs=0.05)


def test_truncation_biases_the_plain_fit_and_the_aware_fit_removes_it() -> None:
    t = np.random.default_rng(2).lognormal(5.41, 1.06, 40_000)
    cut = t[t <= 1000.0]
    plain = fit_lognormal(cut)
    aware = fit_truncated_lognormal(cut, 1000.0)
    assert plain.mu < 5.41 - 0.1  # the cut removes the long tail
    assert aware.mu == pytest.approx(5.41, abs=0.03)
    assert aware.sigma == pytest.approx(1.06, abs=0.03)


def test_bootstrap_resamples_events_not_samples() -> None:
    table = events_table(5.0, 0.8, n_events=300)
    ci = bootstrap_ci(table["time_gap_s"].to_numpy(), table["event_id"].to_numpy(), 400)
    assert ci["mu"][0] < 5.0 < ci["mu"][1]
    # naive sample bootstrap treats ~5000 samples as independent: far too narrow
    naive = bootstrap_ci(table["time_gap_s"].to_numpy(), np.arange(len(table)), 400)
    assert (ci["mu"][1] - ci["mu"][0]) > 2.5 * (naive["mu"][1] - naive["mu"][0])
    again = bootstrap_ci(table["time_gap_s"].to_numpy(), table["event_id"].to_numpy(), 400)
    assert again == ci  # seeded


def test_goodness_of_fit_prefers_the_true_family() -> None:
    rng = np.random.default_rng(3)
    lognormal = goodness_of_fit(t := rng.lognormal(5.0, 0.9, 4000), fit_lognormal(t))
    assert lognormal["aic_lognormal"] < min(lognormal["aic_gamma"], lognormal["aic_weibull"])
    assert lognormal["ks_statistic"] < 0.03
    weibull = rng.weibull(1.5, 4000) * 200.0
    scores = goodness_of_fit(weibull, fit_lognormal(weibull))
    assert scores["aic_weibull"] < scores["aic_lognormal"]


def test_fit_reward_writes_toml_and_plot_and_recovers_parameters(tmp_path: Path) -> None:
    events = tmp_path / "events.parquet"
    events_table(5.0, 0.7).to_parquet(events)
    content = fit_reward(
        [events],
        tmp_path / "reward.toml",
        plot=tmp_path / "timegap.png",
        options=FitOptions(by=("direction", "length"), n_boot=200),
    )
    saved = tomllib.loads((tmp_path / "reward.toml").read_text())
    block = saved["time_gap"]
    assert block["mu"] == pytest.approx(5.0, abs=0.1)
    assert block["sigma"] == pytest.approx(0.7, abs=0.1)
    assert 590 <= block["n_events"] <= 600  # events with a time gap inside (0, 1000] s
    assert block["ci95"]["mu"][0] < block["mu"] < block["ci95"]["mu"][1]
    assert set(block["by_direction"]) == {"upstream", "downstream"}
    # followers of 80 to 139 m fall in all four classes
    assert set(block["by_length"]) == {"0-86m", "86-111m", "111-136m", "136m+"}
    assert "reward" not in saved  # beta is a training choice, not calibration
    assert len(saved["provenance"]["inputs"][0]["sha256"]) == 64
    assert content["time_gap"]["mu"] == block["mu"]
    assert (tmp_path / "timegap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    law = load_time_gap_law(tmp_path / "reward.toml")  # what train reads, strictly
    assert (law.mu, law.sigma, law.t_max_s) == (block["mu"], block["sigma"], 1000.0)


def test_per_event_and_truncated_choices(tmp_path: Path) -> None:
    events = tmp_path / "events.csv"
    events_table(5.41, 1.06, n_events=2000).to_csv(events, index=False)
    per_event = fit_reward([events], tmp_path / "a.toml", options=FitOptions(per="event", n_boot=0))
    assert per_event["time_gap"]["n_samples"] == per_event["time_gap"]["n_events"]
    aware = fit_reward([events], tmp_path / "b.toml", options=FitOptions(fit="truncated", n_boot=0))
    block = aware["time_gap"]
    assert block["fit"] == "truncated"
    assert block["mu"] == block["truncated"]["mu"] > block["plain"]["mu"]
    assert block["n_cut_above_t_max"] > 0
    # events without time_gap_cap_s: the cap-aware fit is the one at t_max, and says so
    assert block["cap_aware"] == block["truncated"]
    assert block["caps"].startswith("t_max only")
    with pytest.raises(ConfigError, match="fit must be one of"):
        FitOptions(fit="truncation")


def capped_samples(
    max_gap_m: float, n: int = 60_000, seed: int = 4
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lognormal(5.41, 1.06) time gaps seen by an extraction with ``max_gap_m``.

    Returns the kept time gaps (s), their caps ``min(1000, max_gap / v)`` (s) and event ids
    (groups of 20 samples).
    """
    rng = np.random.default_rng(seed)
    t = rng.lognormal(5.41, 1.06, n)
    speed_ms = rng.uniform(1.0, 5.0, n)
    cap = np.minimum(1000.0, max_gap_m / speed_ms)
    kept = t <= cap
    return t[kept], cap[kept], np.arange(kept.sum()) // 20


def test_the_capped_fit_recovers_the_law_under_any_gap_cap() -> None:
    fits = {}
    for max_gap_m in (3000.0, 10_000.0):
        t, cap, _ = capped_samples(max_gap_m)
        fits[max_gap_m] = fit_capped_lognormal(t, cap)
        assert fits[max_gap_m].mu == pytest.approx(5.41, abs=0.03)
        assert fits[max_gap_m].sigma == pytest.approx(1.06, abs=0.03)
        if max_gap_m == 3000.0:  # a fit that knows only t_max is biased by the gap cap
            assert fit_truncated_lognormal(t, 1000.0).mu < 5.41 - 0.05
    assert abs(fits[3000.0].mu - fits[10_000.0].mu) <= 0.05
    assert abs(fits[3000.0].sigma - fits[10_000.0].sigma) <= 0.05
    # one cap for all is the truncation-aware fit
    t, _, _ = capped_samples(10_000.0)
    same = fit_capped_lognormal(t, np.full(len(t), 1000.0))
    assert same == fit_truncated_lognormal(t, 1000.0)


def test_the_capped_bootstrap_refits_each_replicate() -> None:
    t, cap, event = capped_samples(3000.0, n=20_000)
    ci = bootstrap_ci(t, event, 300, cap_s=cap)
    fit = fit_capped_lognormal(t, cap)  # the interval is around the capped fit
    assert ci["mu"][0] < fit.mu < ci["mu"][1]
    assert ci["sigma"][0] < fit.sigma < ci["sigma"][1]
    assert abs(np.mean(ci["mu"]) - 5.41) < 0.05
    assert abs(np.mean(ci["sigma"]) - 1.06) < 0.05
    plain = bootstrap_ci(t, event, 300)
    assert plain["mu"][1] < 5.41 - 0.1  # the plain fit's interval misses the law
    assert bootstrap_ci(t, event, 300, cap_s=cap) == ci  # seeded


def test_fit_reward_uses_the_caps_extraction_writes(tmp_path: Path) -> None:
    t, cap, event = capped_samples(3000.0, n=30_000)
    # extraction writes max_gap / v, which is above t_max for slow followers
    above = np.where(cap < 1000.0, cap, 1500.0)
    frame = pd.DataFrame({"event_id": event, "time_gap_s": t, "time_gap_cap_s": above})
    frame.to_parquet(tmp_path / "events.parquet")
    block = fit_reward([tmp_path / "events.parquet"], tmp_path / "r.toml", options=FitOptions())[
        "time_gap"
    ]
    assert block["fit"] == "cap_aware"
    assert (block["mu"], block["sigma"]) == (block["cap_aware"]["mu"], block["cap_aware"]["sigma"])
    assert block["mu"] == pytest.approx(5.41, abs=0.04)
    assert block["truncated"]["mu"] < block["mu"] - 0.05
    assert block["n_capped_below_t_max"] == int((cap < 1000.0).sum())
    assert block["ci95"]["mu"][0] < 5.41 < block["ci95"]["mu"][1]
    assert load_time_gap_law(tmp_path / "r.toml").mu == block["mu"]


def test_bad_inputs_write_nothing(tmp_path: Path) -> None:
    out = tmp_path / "reward.toml"
    few = events_table(5.0, 0.5, n_events=2)
    few.iloc[:20].to_parquet(tmp_path / "few.parquet")
    with pytest.raises(FitError, match=r"few\.parquet: need at least 30"):
        fit_reward([tmp_path / "few.parquet"], out)
    long = events_table(9.0, 0.1, n_events=40)
    long.to_parquet(tmp_path / "long.parquet")
    with pytest.raises(FitError, match=r"long\.parquet: no time gap in \(0, 1000\] s"):
        fit_reward([tmp_path / "long.parquet"], out)
    events_table(5.0, 0.5).iloc[:0].to_parquet(tmp_path / "empty.parquet")
    with pytest.raises(FitError, match=r"empty\.parquet: no following samples"):
        fit_reward([tmp_path / "empty.parquet"], out)
    pd.DataFrame({"gap_m": [1.0]}).to_parquet(tmp_path / "cols.parquet")
    with pytest.raises(
        InputError, match=r"missing required column\(s\) \['event_id', 'time_gap_s'\]"
    ):
        fit_reward([tmp_path / "cols.parquet"], out)
    summary = pd.DataFrame({"event_id": [0], "n_samples": [9], "median_time_gap_s": [80.0]})
    summary.to_csv(tmp_path / "events.csv", index=False)  # extract's --summary, given by mistake
    with pytest.raises(InputError, match=r"per-event summary \(--summary\).*per-sample file"):
        fit_reward([tmp_path / "events.csv"], out)
    with pytest.raises(ConfigError):
        FitOptions(per="vessel")
    assert not out.exists()


def test_cli_fit_reward(tmp_path: Path) -> None:
    events = tmp_path / "events.parquet"
    events_table(5.2, 0.9).to_parquet(events)
    runner = CliRunner()
    result = runner.invoke(
        app, ["fit-reward", str(events), "-o", str(tmp_path / "r.toml"), "--bootstrap", "100"]
    )
    assert result.exit_code == 0, result.output
    assert "Time-gap fit" in result.output
    bad = runner.invoke(
        app, ["fit-reward", str(tmp_path / "none.parquet"), "-o", str(tmp_path / "x.toml")]
    )
    assert bad.exit_code == 2
    assert "none.parquet: no such file" in bad.output
    assert "aisfollow fit-reward" in runner.invoke(app, ["fit-reward", "--help"]).output


def test_sample_bounds_cut_at_t_max_and_never_below_the_sample() -> None:
    t = np.array([100.0, 500.0, 900.0, 300.0])
    cap = np.array([np.nan, 2000.0, 899.9999, 400.0])
    np.testing.assert_array_equal(sample_bounds(t, cap, 1000.0), [1000.0, 1000.0, 900.0, 400.0])
