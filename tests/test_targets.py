"""Issue 17's targets on validate reports: each target's pass, fail and not measured."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd
import pytest
from aisfollow_cli.main import app
from typer.testing import CliRunner

from ais_follow.configs import load_config
from ais_follow.errors import ConfigError
from ais_follow.reward.function import RewardConfig
from ais_follow.validation.config import ValidateConfig
from ais_follow.validation.controllers import IDMController, IDMParams
from ais_follow.validation.job import _metrics_rows
from ais_follow.validation.scenarios import sine_scenario, validation_world
from ais_follow.validation.targets import (
    FAIL,
    NOT_MEASURED,
    PASS,
    TargetConfig,
    ValidationReport,
    check_targets,
    targets_markdown,
    with_baseline,
)
from ais_follow.validation.targets_job import read_report

runner = CliRunner()


def _row(scenario: str, controller: str = "rl", follower: int = 1, **values: float) -> dict:
    row = {
        "scenario": scenario,
        "controller": controller,
        "follower": follower,
        "collided": 0,
        "grounded": 0,
        "min_gap_m": 300.0,
        "settled_gap_m": 200.0,
        "rms_power_rate_w_s": 2000.0,
        "mean_study_reward": 0.0022,
        "string_stability_ratio": float("nan"),
        "string_stability_ptp_ratio": float("nan"),
    }
    return {**row, **values}


def _cases() -> pd.DataFrame:
    rows = [
        _row("ar1"),
        _row("ar1", "idm", mean_study_reward=0.0021),
        _row("sine", settled_gap_m=240.0),
        _row("rhine", min_gap_m=250.0),
        *[
            _row("platoon", follower=f, string_stability_ratio=0.9, string_stability_ptp_ratio=1.0)
            for f in range(1, 6)
        ],
        _row("replay"),
        _row("sine", "idm", collided=1),  # the baseline's failures are not the policy's
    ]
    return pd.DataFrame(rows)


def _episodes(n: int = 500, **values: float) -> pd.DataFrame:
    rows = [{**_row("ar1", min_gap_m=200.0 + e), "episode": e, "unavoidable": 0} for e in range(n)]
    frame = pd.DataFrame(rows)
    for column, value in values.items():
        frame.loc[0, column] = value
    return frame


def _variants(n: int = 50) -> pd.DataFrame:
    rows = [
        {**_row(scenario, follower=f), "variant": v}
        for scenario, followers in (("sine", 1), ("rhine", 1), ("platoon", 5))
        for v in range(n)
        for f in range(1, followers + 1)
    ]
    return pd.DataFrame(rows)


def _ar1_only(seed: int, episodes: pd.DataFrame | None = None) -> ValidationReport:
    metrics = pd.DataFrame([_row("ar1"), _row("ar1", "idm", mean_study_reward=0.0021)])
    return ValidationReport(
        f"r{seed}", metrics, _episodes() if episodes is None else episodes, None, seed
    )


def _complete(**changes: object) -> list[ValidationReport]:
    first = ValidationReport("r1", _cases(), _episodes(), _variants(), 1)
    reports = [first, _ar1_only(2), _ar1_only(3)]
    return [dataclasses.replace(reports[0], **changes), *reports[1:]] if changes else reports


def _status(reports: list[ValidationReport], config: TargetConfig | None = None) -> pd.Series:
    table = check_targets(reports, config or TargetConfig())
    return table.set_index("target")["status"]


def test_reports_that_meet_every_target_pass_every_target() -> None:
    table = check_targets(_complete(), TargetConfig())
    assert table["status"].eq(PASS).all(), table[["target", "status", "measured"]]
    by = table.set_index("target")
    assert by.loc["ar1_min_gap", "value"] == 200.0  # the least over the three batches
    assert "of 1500" in by.loc["ar1_min_gap", "measured"]
    assert by.loc["sine_settled_gap", "value"] == 240.0
    assert by.loc["ar1_reward", "value"] == pytest.approx(0.0022 / 0.0021 - 1)
    assert "150 of 150" not in by.loc["variants_safe", "measured"]
    assert "platoon: 0 of 50" in by.loc["variants_safe", "measured"]


@pytest.mark.parametrize(
    ("target", "scenario", "column", "value"),
    [
        ("cases_safe", "replay", "grounded", 1),
        ("sine_settled_gap", "sine", "settled_gap_m", 251.0),
        ("rhine_min_gap", "rhine", "min_gap_m", 199.0),
        ("platoon_string_stability", "platoon", "string_stability_ptp_ratio", 1.06),
        ("platoon_string_stability", "platoon", "string_stability_ratio", 1.01),
    ],
)
def test_a_case_that_misses_fails_its_target_alone(
    target: str, scenario: str, column: str, value: float
) -> None:
    cases = _cases()
    where = (cases["controller"] == "rl") & (cases["scenario"] == scenario)
    cases.loc[where & (cases["follower"] == where.sum()), column] = value  # the last follower
    status = _status(_complete(metrics=cases))
    assert status[target] == FAIL
    assert (status.drop(target) == PASS).all()


def test_the_sine_range_is_inclusive_and_too_close_fails() -> None:
    for gap, expected in ((100.0, PASS), (250.0, PASS), (99.0, FAIL)):
        cases = _cases()
        cases.loc[(cases.controller == "rl") & (cases.scenario == "sine"), "settled_gap_m"] = gap
        assert _status(_complete(metrics=cases))["sine_settled_gap"] == expected


def test_a_variant_that_grounds_fails_and_too_few_variants_are_not_measured() -> None:
    variants = _variants()
    variants.loc[
        (variants.scenario == "platoon") & (variants.variant == 7) & (variants.follower == 4),
        "grounded",
    ] = 1
    table = check_targets(_complete(variants=variants), TargetConfig()).set_index("target")
    assert table.loc["variants_safe", "status"] == FAIL
    assert table.loc["variants_safe", "value"] == 1  # one variant, however many followers
    fewer = _variants(49)
    assert _status(_complete(variants=fewer))["variants_safe"] == NOT_MEASURED


def test_ar1_batches_count_once_per_seed_and_need_their_size() -> None:
    reports = _complete()
    repeated = [reports[0], reports[1], dataclasses.replace(reports[2], seed=2)]
    status = _status(repeated)
    for target in ("ar1_safe", "ar1_safe_avoidable", "ar1_min_gap", "ar1_reward"):
        assert status[target] == NOT_MEASURED
    short = [reports[0], reports[1], _ar1_only(3, _episodes(499))]
    assert _status(short)["ar1_safe"] == NOT_MEASURED
    assert _status(short, TargetConfig(ar1_batch_episodes=499))["ar1_safe"] == PASS
    unknown = [dataclasses.replace(r, seed=None) for r in reports]  # three reports, no seeds
    assert _status(unknown)["ar1_safe"] == PASS


def test_one_failure_fails_however_little_was_measured() -> None:
    single = [ValidationReport("r1", _cases(), _episodes(20, collided=1), None, 1)]
    status = _status(single)
    assert status["ar1_safe"] == FAIL
    assert status["variants_safe"] == NOT_MEASURED


def test_unavoidable_groundings_fail_the_target_but_not_the_proposed_measure() -> None:
    episodes = _episodes(grounded=1, unavoidable=1)
    table = check_targets(
        [_complete()[0], _ar1_only(2, episodes), _ar1_only(3)], TargetConfig()
    ).set_index("target")
    assert table.loc["ar1_safe", "status"] == FAIL
    assert table.loc["ar1_safe_avoidable", "status"] == PASS
    assert "1 unavoidable" in table.loc["ar1_safe_avoidable", "measured"]
    avoidable = _episodes(grounded=1)
    status = _status([_complete()[0], _ar1_only(2, avoidable), _ar1_only(3)])
    assert status["ar1_safe_avoidable"] == FAIL


def test_the_least_gap_the_power_rate_and_the_reward_each_fail_on_one_batch() -> None:
    close = _status([_complete()[0], _ar1_only(2, _episodes(min_gap_m=99.9)), _ar1_only(3)])
    assert close["ar1_min_gap"] == FAIL
    jerky = _status(
        [_complete()[0], _ar1_only(2, _episodes(rms_power_rate_w_s=10_001.0)), _ar1_only(3)]
    )
    assert jerky["rms_power_rate"] == FAIL
    behind = _ar1_only(3)
    behind.metrics.loc[behind.metrics.controller == "rl", "mean_study_reward"] = 0.00209
    table = check_targets([*_complete()[:2], behind], TargetConfig()).set_index("target")
    assert table.loc["ar1_reward", "status"] == FAIL
    assert table.loc["ar1_reward", "value"] == pytest.approx(0.00209 / 0.0021 - 1)
    variants = _variants()
    variants.loc[variants.index[-1], "rms_power_rate_w_s"] = 12_000.0
    table = check_targets(_complete(variants=variants), TargetConfig()).set_index("target")
    assert table.loc["rms_power_rate", "status"] == FAIL
    assert "platoon variant 49" in table.loc["rms_power_rate", "measured"]


def test_missing_scenarios_are_not_measured_and_the_markdown_says_so() -> None:
    reports = [_ar1_only(1)]
    table = check_targets(reports, TargetConfig())
    status = table.set_index("target")["status"]
    assert status["cases_safe"] == NOT_MEASURED
    assert status["sine_settled_gap"] == NOT_MEASURED
    assert status["platoon_string_stability"] == NOT_MEASURED
    text = targets_markdown(table, reports, TargetConfig())
    assert "`r1` (seed 1)" in text
    assert f"{(status == NOT_MEASURED).sum()} not measured" in text
    assert "| target | requirement | rl | measured |" in text


def test_the_baseline_is_checked_on_the_same_reports_beside() -> None:
    table = with_baseline(_complete(), TargetConfig()).set_index("target")
    assert (table["status"] == PASS).all()
    assert table.loc["cases_safe", "baseline_status"] == FAIL  # its sine case collides
    assert "sine (r1)" in table.loc["cases_safe", "baseline_measured"]
    assert table.loc["ar1_min_gap", "baseline_status"] == NOT_MEASURED  # no IDM episodes here
    assert table.loc["ar1_min_gap", "baseline_measured"] == "no AR(1) batch"
    assert table.loc["ar1_reward", "baseline_status"] == ""  # the comparison is not its own
    text = targets_markdown(table.reset_index(), _complete(), TargetConfig())
    assert "| target | requirement | rl | measured | idm | idm: measured |" in text


def test_target_config_is_validated_and_strict_in_toml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="sine_settled_gap_m"):
        TargetConfig(sine_settled_gap_m=(250.0, 100.0))
    with pytest.raises(ConfigError, match="controller and baseline"):
        TargetConfig(controller="idm")
    with pytest.raises(ConfigError, match="ar1_batches"):
        TargetConfig(ar1_batches=0)
    path = tmp_path / "targets.toml"
    path.write_text("ar1_min_gap_m = 150.0\nrhine_gap = 1.0\n")
    with pytest.raises(ConfigError, match="rhine_gap"):
        load_config(TargetConfig, path)
    path.write_text("ar1_min_gap_m = 150.0\n")
    assert load_config(TargetConfig, path).ar1_min_gap_m == 150.0


def test_read_report_names_the_folder_or_file_it_cannot_use(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"no metrics\.csv"):
        read_report(tmp_path)
    pd.DataFrame({"scenario": ["sine"]}).to_csv(tmp_path / "metrics.csv", index=False)
    with pytest.raises(ConfigError, match=r"metrics.csv: not a validate table.*controller"):
        read_report(tmp_path)


def test_validate_records_its_settings_and_targets_reads_them(tmp_path: Path) -> None:
    """validate.toml repeats the run; targets reads the seed and the tables validate wrote."""
    report = tmp_path / "v"
    args = ["validate", "--scenarios", "ar1", "--episodes", "6", "--seed", "4242"]
    result = runner.invoke(app, [*args, "--out", str(report), "--quiet"])
    assert result.exit_code == 0, result.output
    settings = load_config(ValidateConfig, report / "validate.toml")
    assert (settings.seed, settings.episodes, settings.scenarios) == (4242, 6, ("ar1",))
    assert "policy: " in (report / "validate.toml").read_text().splitlines()[0]
    again = tmp_path / "again"
    result = runner.invoke(
        app, ["validate", "--config", str(report / "validate.toml"), "--out", str(again), "-q"]
    )
    assert result.exit_code == 0, result.output
    first, second = (pd.read_csv(f / "ar1_episodes.csv") for f in (report, again))
    pd.testing.assert_frame_equal(first, second)

    out = tmp_path / "t"
    result = runner.invoke(app, ["targets", str(report), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "seed 4242" in result.output
    table = pd.read_csv(out / "targets.csv").set_index("target")
    rl = first[first["controller"] == "rl"]
    assert table.loc["ar1_min_gap", "value"] == pytest.approx(rl["min_gap_m"].min())
    assert table.loc["ar1_safe", "status"] in (NOT_MEASURED, FAIL)  # 6 episodes, one batch
    assert table.loc["sine_settled_gap", "status"] == NOT_MEASURED
    assert (out / "targets.md").read_text().startswith("# Issue 17 targets")
    failed = (table["status"] == FAIL).any()
    strict = runner.invoke(app, ["targets", str(report), "--out", str(out), "--strict", "-q"])
    assert strict.exit_code == int(failed)
    forced = tmp_path / "strict.toml"
    forced.write_text("ar1_min_gap_m = 1.0e6\n")  # no episode keeps a gap of 1000 km
    strict = runner.invoke(
        app, ["targets", str(report), "--out", str(out), "--config", str(forced), "--strict", "-q"]
    )
    assert strict.exit_code == 1


def test_validate_runs_another_idm_when_told_and_targets_says_so(tmp_path: Path) -> None:
    """--idm-speed and --idm-time-gap set both IDM baselines' law, recorded and reported."""
    base = ["validate", "--scenarios", "sine", "--controllers", "idm", "-q"]
    result = runner.invoke(app, [*base, "--out", str(tmp_path / "default")])
    assert result.exit_code == 0, result.output
    changed = [*base, "--idm-speed", "5.0", "--idm-time-gap", "50", "--out", str(tmp_path / "c")]
    result = runner.invoke(app, changed)
    assert result.exit_code == 0, result.output
    settings = load_config(ValidateConfig, tmp_path / "c" / "validate.toml")
    assert (settings.idm_desired_speed_ms, settings.idm_time_gap_s) == (5.0, 50.0)
    default, closer = (
        pd.read_csv(tmp_path / f / "metrics.csv").iloc[0]["settled_gap_m"] for f in ("default", "c")
    )
    world = validation_world(RewardConfig())
    law = IDMController(world.vessel, IDMParams(time_gap_s=50.0, desired_speed_ms=5.0))
    expected = _metrics_rows("sine", "idm", sine_scenario(world, law), world)[0]["settled_gap_m"]
    assert closer == pytest.approx(expected)
    assert closer < default - 50.0  # a shorter time gap: a closer IDM
    out = tmp_path / "t"
    result = runner.invoke(app, ["targets", str(tmp_path / "c"), "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    text = (out / "targets.md").read_text()
    assert "its IDM is not validate's default: time gap 50 s, desired speed 5 m/s" in text
    plain = runner.invoke(app, ["targets", str(tmp_path / "default"), "--out", str(out), "-q"])
    assert plain.exit_code == 0, plain.output
    assert "not validate's default" not in (out / "targets.md").read_text()
    with pytest.raises(ConfigError, match="idm_desired_speed_ms must be finite and positive"):
        ValidateConfig(idm_desired_speed_ms=0.0)
