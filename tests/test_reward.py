"""The reward function against values computed by hand."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from ais_follow.errors import AisFollowWarning, ConfigError
from ais_follow.reward.config import TimeGapLaw, load_time_gap_law
from ais_follow.reward.function import (
    RewardConfig,
    comfort_penalty,
    lognormal_density,
    time_gap_s,
)


def test_lognormal_density_by_hand() -> None:
    # T = exp(mu): the exponent vanishes, f = 1 / (T sigma sqrt(2 pi))
    t = math.exp(5.41)
    expected = 1.0 / (t * 1.06 * math.sqrt(2 * math.pi))
    assert lognormal_density(np.array([t]), 5.41, 1.06)[0] == pytest.approx(expected, rel=1e-12)
    # T = 100 s with the study's parameters, worked out step by step
    z = (math.log(100.0) - 5.41) / 1.06
    by_hand = math.exp(-0.5 * z * z) / (100.0 * 1.06 * math.sqrt(2 * math.pi))
    assert lognormal_density(np.array([100.0]), 5.41, 1.06)[0] == pytest.approx(by_hand, rel=1e-12)
    assert by_hand == pytest.approx(0.0028211, rel=1e-4)


def test_density_matches_scipy_and_the_zhu_2020_car_parameters() -> None:
    t = np.array([0.5, 1.0, 1.5, 2.0, 3.0])
    mu, sigma = 0.4226, 0.4365  # Zhu et al. 2020, car following (time headway in s)
    expected = stats.lognorm(s=sigma, scale=math.exp(mu)).pdf(t)
    np.testing.assert_allclose(lognormal_density(t, mu, sigma), expected, rtol=1e-12)
    # their density peaks at the mode exp(mu - sigma^2), about 1.26 s
    mode = math.exp(mu - sigma**2)
    assert mode == pytest.approx(1.2612, abs=1e-3)
    # at the mode the exponent is -sigma^2 / 2: f = exp(-0.0953) / (1.2612 * 0.4365 * 2.5066)
    assert lognormal_density(np.array([mode]), mu, sigma)[0] == pytest.approx(0.6588, abs=1e-3)


def test_no_time_gap_no_safety_reward() -> None:
    t = time_gap_s(np.array([300.0, 300.0, 300.0, -5.0]), np.array([3.0, 0.0, -1.0, 2.0]))
    assert t[0] == 100.0
    assert np.isnan(t[1])
    assert np.isnan(t[2])
    density = lognormal_density(t, 5.41, 1.06)
    np.testing.assert_array_equal(density[1:], [0.0, 0.0, 0.0])


def test_comfort_penalty_and_full_reward() -> None:
    # a power step of 100 kW in one 1 s step with P_max = 1 MW: (1 / 1e6 * 1e5)^2 = 0.01
    assert comfort_penalty(np.array([1e5]), 1.0, 1e6)[0] == pytest.approx(0.01)
    config = RewardConfig()
    terms = config.terms(np.array([300.0]), np.array([3.0]), np.array([1e5]), 1.0, 1e6)
    safety = lognormal_density(np.array([100.0]), 5.41, 1.06)[0]
    assert terms["reward"][0] == pytest.approx(safety - 0.0004 * 0.01)
    assert config.mode_s == pytest.approx(math.exp(5.41 - 1.06**2))


def test_time_gap_law_file_and_validation(tmp_path: Path) -> None:
    path = tmp_path / "reward.toml"
    path.write_text("[time_gap]\nmu = 5.0\nsigma = 0.8\nt_max_s = 900\n")
    law = load_time_gap_law(path)
    assert (law.mu, law.sigma, law.t_max_s, law.source) == (5.0, 0.8, 900.0, str(path))
    # the law replaces mu, sigma and t_max_s; beta is a training choice and stays
    applied = law.apply(RewardConfig(beta=0.5))
    assert (applied.mu, applied.sigma, applied.t_max_s, applied.beta) == (5.0, 0.8, 900.0, 0.5)
    assert load_time_gap_law(_write(path, "[time_gap]\nmu = 5.0\nsigma = 0.8\n")).t_max_s == (
        TimeGapLaw().t_max_s
    )
    cases = {
        "[time_gap]\nmu = 5.0\n": "missing key\\(s\\) \\['sigma'\\]",
        "[time_gap]\nmu = 5.0\nsigma = -1\n": "sigma must be in",
        '[time_gap]\nmu = "5.41"\nsigma = 1.0\n': "mu: expected a finite number",
        "[time_gap]\nmu = 5.4\nsigma = true\n": "sigma: expected a finite number",
        "[time_gap]\nmu = nan\nsigma = 1.0\n": "mu: expected a finite number",
        "[time_gap]\nmu = 5.4\nsigma = inf\n": "sigma: expected a finite number",
        "[time_gap]\nmu = 5.4\nsigma = 1.0\nsigmma = 2\n": "unknown key\\(s\\) \\['sigmma'\\]",
        "[time_gap]\nmu = 5.4\nsigma = 1.0\n[reward]\nbetta = 0.5\n": "unknown key",
        "[time_gap]\nmu = 5.4\nsigma = 1.0\n[rewards]\n": "unknown table",
        "mu = 5.4\n": "unknown table",
        "[reward]\nbeta = 1.0\n": "needs a \\[time_gap\\] table",
    }
    for text, message in cases.items():
        with pytest.raises(ConfigError, match=message) as caught:
            load_time_gap_law(_write(path, text))
        assert str(path) in str(caught.value)
    with pytest.raises(ConfigError, match="cannot read"):
        load_time_gap_law(tmp_path / "missing.toml")


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_old_reward_file_beta_is_ignored_with_a_warning(tmp_path: Path) -> None:
    path = _write(
        tmp_path / "old.toml", "[time_gap]\nmu = 5.0\nsigma = 0.8\n[reward]\nbeta = 0.7\n"
    )
    with pytest.warns(AisFollowWarning, match="beta = 0.7 is ignored"):
        law = load_time_gap_law(path)
    assert law.apply(RewardConfig()).beta == RewardConfig().beta
