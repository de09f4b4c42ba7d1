"""The chance of passing the AR(1) targets on a fresh set, estimated from pooled episodes."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from aisfollow_cli.main import app
from typer.testing import CliRunner

from ais_follow.configs import load_config
from ais_follow.errors import ConfigError
from ais_follow.validation.config import ChanceConfig
from ais_follow.validation.pass_chance import (
    ALL_TARGETS,
    EpisodeFailures,
    _set_passes,
    chance_markdown,
    chance_of_none,
    chance_table,
    draw_sets,
    pooled_episodes,
    rate_interval,
    versus_table,
)
from ais_follow.validation.targets import PASS, TargetConfig, ValidationReport

runner = CliRunner()


def _failures(n: int, reward: np.ndarray | None = None, **failing: list[int]) -> EpisodeFailures:
    """Episodes of which those listed per field fail it (the others pass everything)."""

    def flags(name: str) -> np.ndarray:
        out = np.zeros(n, dtype=bool)
        out[failing.get(name, [])] = True
        return out

    return EpisodeFailures(
        unsafe=flags("unsafe"),
        unsafe_avoidable=flags("unsafe_avoidable"),
        below_min_gap=flags("below_min_gap"),
        above_rms_power_rate=flags("above_rms_power_rate"),
        study_reward=np.full(n, 0.002) if reward is None else reward,
    )


def _table(
    controller: EpisodeFailures,
    baseline: EpisodeFailures | None,
    batches: int = 3,
    size: int = 10,
    **config: int,
) -> pd.DataFrame:
    targets = TargetConfig(ar1_batches=batches, ar1_batch_episodes=size)
    return chance_table(controller, baseline, targets, ChanceConfig(**config))


def _chance(table: pd.DataFrame, target: str, controller: str = "rl") -> float:
    row = table[(table["target"] == target) & (table["controller"] == controller)]
    return float(row["chance"].iloc[0])


def test_chance_of_none_is_the_hypergeometric_chance_and_the_drawn_sets_find_it() -> None:
    """C(N - k, n) / C(N, n); the drawn sets' share agrees within four standard errors."""
    assert chance_of_none(1, 4, 2) == pytest.approx(3 / 6)
    assert chance_of_none(2, 5, 2) == pytest.approx(math.comb(3, 2) / math.comb(5, 2))
    assert chance_of_none(0, 100, 100) == 1.0
    assert chance_of_none(3, 10, 8) == 0.0  # 8 of 10 distinct episodes must hold one of 3
    with pytest.raises(ConfigError, match="cannot draw 11 episodes from 10"):
        chance_of_none(0, 10, 11)
    rng = np.random.default_rng(3)
    failing = np.zeros(400, dtype=bool)
    failing[rng.choice(400, 7, replace=False)] = True
    positions = draw_sets(400, 60, 8000, rng)
    assert (np.sort(positions, axis=1)[:, 1:] != np.sort(positions, axis=1)[:, :-1]).all()
    share = _set_passes(positions, failing, None, 3).mean()
    exact = chance_of_none(7, 400, 60)
    assert share == pytest.approx(exact, abs=4 * math.sqrt(exact * (1 - exact) / 8000))


def test_the_rate_interval_holds_the_chance_and_stays_open_at_no_failure() -> None:
    """Garwood's interval of the rate, as a chance of none in n; at k = 0 its low end < 1."""
    low, high = rate_interval(0, 20000, 1500, 0.95)
    assert high == 1.0
    assert low == pytest.approx(math.exp(-1500 * 3.6889 / 20000), rel=1e-3)
    low, high = rate_interval(12, 20000, 1500, 0.95)
    assert low < chance_of_none(12, 20000, 1500) < high
    wider = rate_interval(12, 20000, 1500, 0.99)
    assert wider[0] < low
    assert wider[1] > high


def test_the_reward_target_is_checked_batch_by_batch_as_an_enumeration_finds() -> None:
    """Two batches of two from six episodes: the drawn share is the exact one of all 360
    ordered draws (each batch's summed margin at least 0), to four standard errors."""
    margin = np.array([3.0, -1.0, -1.0, -1.0, 2.0, -5.0])
    passes = [
        margin[list(draw[:2])].sum() >= 0 and margin[list(draw[2:])].sum() >= 0
        for draw in itertools.permutations(range(6), 4)
    ]
    exact = float(np.mean(passes))
    assert 0 < exact < 1
    baseline = _failures(6, reward=np.zeros(6))
    table = _table(_failures(6, reward=margin), baseline, batches=2, size=2, draws=20000)
    se = math.sqrt(exact * (1 - exact) / 20000)
    assert _chance(table, "ar1_reward") == pytest.approx(exact, abs=4 * se)
    row = table[table["target"] == "ar1_reward"].iloc[0]
    assert row["mc_se"] == pytest.approx(se, rel=0.05)
    assert row["low"] <= row["chance"] <= row["high"]


def test_a_controller_ahead_everywhere_passes_the_reward_and_one_behind_never() -> None:
    ahead = _failures(200, reward=np.full(200, 0.0022))
    behind = _failures(200, reward=np.full(200, 0.0020))
    idm = _failures(200, reward=np.full(200, 0.0021))
    assert _chance(_table(ahead, idm), "ar1_reward") == 1.0
    assert _chance(_table(behind, idm), "ar1_reward") == 0.0
    assert _chance(_table(behind, idm), ALL_TARGETS) == 0.0
    assert _chance(_table(behind, None), ALL_TARGETS) == 1.0  # no baseline: no reward target
    assert "ar1_reward" not in set(_table(behind, None)["target"])


def test_the_targets_together_count_an_episode_once_whatever_it_fails() -> None:
    """The joint chance is the chance of none of the union of failing episodes: an episode
    that grounds and comes close counts once, two apart count twice."""
    n, drawn = 300, 30
    same = _table(_failures(n, unsafe=[5], below_min_gap=[5]), None, draws=20000)
    apart = _table(_failures(n, unsafe=[5], below_min_gap=[9]), None, draws=20000)
    for table, failing in ((same, 1), (apart, 2)):
        exact = chance_of_none(failing, n, drawn)
        se = math.sqrt(exact * (1 - exact) / 20000)
        assert _chance(table, ALL_TARGETS) == pytest.approx(exact, abs=4 * se)
        assert _chance(table, "ar1_safe") == pytest.approx(chance_of_none(1, n, drawn))
    assert _chance(same, ALL_TARGETS) > _chance(apart, ALL_TARGETS)
    rms = _table(_failures(n, above_rms_power_rate=[1, 2, 3]), None)
    assert _chance(rms, "ar1_rms_power_rate") == pytest.approx(chance_of_none(3, n, drawn))
    assert _chance(rms, "ar1_safe") == 1.0


def test_the_baseline_gets_its_own_rows_and_unavoidable_episodes_their_own_target() -> None:
    rl = _failures(100, unsafe=[1, 2], unsafe_avoidable=[2])
    idm = _failures(100, unsafe=[1], unsafe_avoidable=[])
    table = _table(rl, idm, batches=1, size=20)
    assert _chance(table, "ar1_safe") == pytest.approx(chance_of_none(2, 100, 20))
    assert _chance(table, "ar1_safe_avoidable") == pytest.approx(chance_of_none(1, 100, 20))
    assert _chance(table, "ar1_safe", "idm") == pytest.approx(chance_of_none(1, 100, 20))
    assert _chance(table, "ar1_safe_avoidable", "idm") == 1.0
    assert "ar1_reward" not in set(table[table["controller"] == "idm"]["target"])
    markdown = chance_markdown(table, ["r"], TargetConfig(ar1_batches=1, ar1_batch_episodes=20))
    assert "| ar1_safe | rl | 0." in markdown
    assert "(exact)" in markdown
    # without the baseline's own rows, the controller's are the same to the last digit
    targets = TargetConfig(ar1_batches=1, ar1_batch_episodes=20)
    rl = dataclasses.replace(rl, study_reward=np.linspace(0.0, 1.0, 100))
    full = chance_table(rl, idm, targets, ChanceConfig())
    alone = chance_table(rl, idm, targets, ChanceConfig(), baseline_rows=False)
    assert set(alone["controller"]) == {"rl"}
    assert "ar1_reward" in set(alone["target"])
    pd.testing.assert_frame_equal(alone, full[full["controller"] == "rl"])


def test_without_resamples_the_drawn_rows_have_no_interval() -> None:
    table = _table(_failures(50), _failures(50), batches=1, size=10, resamples=0)
    drawn = table[table["target"].isin(["ar1_reward", ALL_TARGETS])]
    assert drawn["low"].isna().all()
    assert (drawn["interval"] == "none").all()


def test_too_few_episodes_for_a_set_is_an_error_naming_the_numbers() -> None:
    with pytest.raises(ConfigError, match="1500 episodes cannot be drawn from 1000"):
        _table(_failures(1000), None, batches=3, size=500)


def _keyed(failures: EpisodeFailures, seed: int = 1) -> EpisodeFailures:
    n = len(failures.unsafe)
    keys = np.column_stack([np.full(n, seed), np.arange(n)])
    return dataclasses.replace(failures, keys=keys)


def test_versus_is_the_paired_difference_on_the_same_sets_and_needs_the_same_episodes() -> None:
    """A controller that fails in the same episodes as another and one more passes no set the
    other fails: the difference is the exact one, and no resample makes it negative."""
    n, targets = 300, TargetConfig(ar1_batches=3, ar1_batch_episodes=10)
    idm = _keyed(_failures(n))
    better = _keyed(_failures(n, unsafe=[3, 70]))
    worse = _keyed(_failures(n, unsafe=[3, 70, 150], below_min_gap=[150, 200]))
    table = versus_table((better, idm), (worse, idm), targets, ChanceConfig(draws=20000))
    rows = table.set_index("target")
    exact = chance_of_none(2, n, 30) - chance_of_none(3, n, 30)
    se = rows.loc["ar1_safe", "mc_se"]
    chances = rows.loc["ar1_safe", ["chance", "other_chance"]]
    unpaired = math.sqrt(sum(c * (1 - c) for c in chances) / 20000)
    assert 0 < se < unpaired / 2  # the same sets for both: far below two independent ones
    assert rows.loc["ar1_safe", "difference"] == pytest.approx(exact, abs=4 * se)
    assert (table["low"] >= 0).all()  # paired: the worse one never passes where it fails
    assert rows.loc["ar1_all", "difference"] > rows.loc["ar1_safe", "difference"]
    assert rows.loc["ar1_reward", "difference"] == 0.0
    same = versus_table((better, idm), (better, idm), targets, ChanceConfig(draws=500))
    assert (same["difference"] == 0).all()
    assert (same["high"] == 0).all()
    shifted = dataclasses.replace(worse, keys=worse.keys + np.array([1, 0]))
    with pytest.raises(ConfigError, match="same AR\\(1\\) episodes"):
        versus_table((better, idm), (shifted, idm), targets, ChanceConfig(draws=10))


def _report(name: str, seed: int | None, episodes: int, baseline: bool = True) -> ValidationReport:
    rows = [
        {
            "scenario": "ar1",
            "controller": controller,
            "follower": 1,
            "collided": 0,
            "grounded": int(controller == "rl" and e == 0),
            "min_gap_m": 200.0 + e,
            "rms_power_rate_w_s": 5000.0,
            "mean_study_reward": 0.002,
            "episode": e,
            "unavoidable": 0,
        }
        for controller in (("rl", "idm") if baseline else ("rl",))
        for e in range(episodes)
    ]
    table = pd.DataFrame(rows)
    return ValidationReport(name, table, table, None, seed)


def test_pooled_episodes_pair_by_episode_skip_a_repeated_seed_and_name_bad_reports() -> None:
    targets = TargetConfig()
    rl, idm, names = pooled_episodes(
        [_report("a", 1, 5), _report("b", 1, 5), _report("c", 2, 7)], targets
    )
    assert names == ["a", "c"]
    assert len(rl.unsafe) == 12
    assert int(rl.unsafe.sum()) == 2
    assert idm is not None
    assert not idm.unsafe.any()
    _, idm, _ = pooled_episodes([_report("a", 1, 5), _report("d", 3, 5, baseline=False)], targets)
    assert idm is None  # one report without the baseline: no reward comparison
    shuffled = _report("e", 4, 5)
    table = shuffled.ar1_episodes
    table.loc[table["controller"] == "idm", "episode"] += 1
    with pytest.raises(ConfigError, match="e: the 'idm' and 'rl' AR\\(1\\) episodes differ"):
        pooled_episodes([shuffled], targets)
    with pytest.raises(ConfigError, match=r"f: no ar1_episodes\.csv"):
        pooled_episodes([ValidationReport("f", pd.DataFrame(), None, None, 5)], targets)
    only_idm = _report("g", 6, 3)
    idm_rows = only_idm.ar1_episodes[only_idm.ar1_episodes["controller"] == "idm"]
    with pytest.raises(ConfigError, match="g: no AR\\(1\\) episodes of 'rl'"):
        pooled_episodes([ValidationReport("g", idm_rows, idm_rows, None, 6)], targets)


def test_chance_config_is_validated_and_strict_in_toml(tmp_path: Path) -> None:
    for bad in ({"draws": 0}, {"resamples": -1}, {"resample_draws": 0}, {"level": 1.0}):
        with pytest.raises(ConfigError):
            ChanceConfig(**bad)
    path = tmp_path / "chance.toml"
    path.write_text("draws = 10\nsamples = 3\n")
    with pytest.raises(ConfigError, match="samples"):
        load_config(ChanceConfig, path)


def test_pass_chance_on_a_set_of_the_whole_pool_is_what_targets_says(tmp_path: Path) -> None:
    """When a set is every episode, each chance is 1 or 0 and matches the targets' pass or
    fail on the same report; the CLI writes both tables and reads its options."""
    report = tmp_path / "v"
    args = ["validate", "--scenarios", "ar1", "--episodes", "12", "--seed", "4343", "-q"]
    result = runner.invoke(app, [*args, "--out", str(report)])
    assert result.exit_code == 0, result.output
    whole = tmp_path / "whole.toml"
    whole.write_text("ar1_batches = 1\nar1_batch_episodes = 12\nar1_min_gap_m = 150.0\n")
    out = tmp_path / "c"
    result = runner.invoke(
        app,
        ["pass-chance", str(report), "--out", str(out), "--config", str(whole), "--draws", "50"],
    )
    assert result.exit_code == 0, result.output
    assert "12 AR(1) episodes pooled" in result.output
    chance = pd.read_csv(out / "pass_chance.csv")
    assert (out / "pass_chance.md").exists()
    assert set(chance["controller"]) == {"rl", "idm"}
    rl = chance[chance["controller"] == "rl"].set_index("target")
    assert set(rl["chance"]) <= {0.0, 1.0}
    result = runner.invoke(
        app, ["targets", str(report), "--out", str(tmp_path / "t"), "--config", str(whole), "-q"]
    )
    assert result.exit_code == 0, result.output
    targets = pd.read_csv(tmp_path / "t" / "targets.csv").set_index("target")
    for target in ("ar1_safe", "ar1_min_gap", "ar1_reward"):
        assert rl.loc[target, "chance"] == float(targets.loc[target, "status"] == PASS), target
    others = pd.read_csv(report / "ar1_episodes.csv")
    assert rl.loc["ar1_safe", "failing_episodes"] == int(
        ((others["controller"] == "rl") & ((others["collided"] + others["grounded"]) > 0)).sum()
    )
    versus_args = ["pass-chance", str(report), "--versus", str(report), "--out", str(out)]
    versus_args += ["--config", str(whole), "--draws", "50", "--resamples", "5", "-q"]
    result = runner.invoke(app, versus_args)
    assert result.exit_code == 0, result.output
    versus = pd.read_csv(out / "pass_chance_versus.csv")
    assert set(versus["target"]) >= {"ar1_safe", "ar1_reward", "ar1_all"}
    assert (versus["difference"] == 0).all()
    assert "## Against" in (out / "pass_chance.md").read_text()
    again = ["pass-chance", str(report), "--out", str(out), "--config", str(whole), "-q"]
    assert runner.invoke(app, [*again, "--draws", "50", "--resamples", "5"]).exit_code == 0
    assert not (out / "pass_chance_versus.csv").exists()  # not this run's comparison
    too_many = tmp_path / "many.toml"
    too_many.write_text("ar1_batches = 2\nar1_batch_episodes = 7\n")
    result = runner.invoke(
        app, ["pass-chance", str(report), "--out", str(out), "--config", str(too_many), "-q"]
    )
    assert result.exit_code != 0
    assert "14 episodes cannot be drawn from 12" in result.output
