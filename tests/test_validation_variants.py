"""Scenario variants, batched chain runs, the safety filter and the study-reward scoring."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from aisfollow_cli.main import app
from typer.testing import CliRunner

from ais_follow.errors import ConfigError
from ais_follow.events.job import DEFAULT_PROFILE
from ais_follow.reward.function import RewardConfig
from ais_follow.river.profile import load_profile
from ais_follow.sim import dynamics
from ais_follow.sim.observation import FollowerState
from ais_follow.validation.config import ValidateConfig, VariantConfig
from ais_follow.validation.controllers import (
    IDMController,
    IDMParams,
    RLController,
    SafetyFilter,
    SafetyFilterParams,
    coasting_min_gap,
)
from ais_follow.validation.job import (
    chosen_controllers,
    run_ar1,
    study_reward,
    variant_markdown,
)
from ais_follow.validation.metrics import scored_reward
from ais_follow.validation.scenarios import (
    ChainCase,
    Leader,
    SineRiver,
    power_schedule,
    run_cases,
    sine_case,
    smooth_steps,
    validation_world,
)
from ais_follow.validation.variants import UNAVOIDABLE_COLLISION, ZeroPower, draw_variants

WORLD = validation_world(RewardConfig(beta=0.5))
PROFILE = load_profile(DEFAULT_PROFILE)


class FullPower:
    """A reckless controller: always full power."""

    name = "full"

    def __call__(self, state: FollowerState) -> np.ndarray:
        return np.full(len(state.speed_ms), WORLD.vessel.p_max_w)


def short(case: ChainCase, duration_s: float = 600.0) -> ChainCase:
    return replace(case, duration_s=duration_s)


def _shipped_controller() -> RLController:
    from ais_follow.resources import SHIPPED_POLICY, bundled
    from ais_follow.rl.policy import load_policy

    return RLController(load_policy(bundled(SHIPPED_POLICY)))


def test_an_actors_action_for_a_row_does_not_depend_on_the_rows_beside_it() -> None:
    actor = _shipped_controller().actor
    rows = np.random.default_rng(5).normal(size=(97, actor.input_size))
    together = actor(rows)
    for size in (1, 2, 3, 5, 8, 13, 32):  # BLAS's kernels differ by size, and its last bits
        apart = np.concatenate([actor(rows[i : i + size]) for i in range(0, len(rows), size)])
        np.testing.assert_array_equal(apart, together, err_msg=f"batches of {size}")
    assert actor(rows[4]) == together[4]  # one observation alone, as a vector


@pytest.mark.parametrize("controller", ["idm", "shipped policy", "idm+filter"])
def test_a_batch_of_cases_runs_as_each_case_alone(controller: str) -> None:
    """Bit for bit: a case's run does not depend on the cases batched beside it."""
    drawn = draw_variants("platoon", 3, 11, WORLD, PROFILE)
    cases = [short(v.case) for v in drawn.variants]
    idm = IDMController(WORLD.vessel, IDMParams())
    driver = {
        "idm": idm,
        "shipped policy": _shipped_controller(),
        # a wide margin at coarse prediction steps: the filter binds, and the test stays short
        "idm+filter": SafetyFilter(idm, WORLD.vessel, SafetyFilterParams(400.0, step_s=30.0)),
    }[controller]
    batch = run_cases(WORLD, cases, driver)
    assert batch.n_cases == 3
    for b, case in enumerate(cases):
        alone = run_cases(WORLD, case, driver)
        for name, values in alone.series.items():
            np.testing.assert_array_equal(batch.series[name][:, b], values[:, 0], err_msg=name)
    # the cases really differ (else the check above proves nothing)
    assert np.ptp(batch.series["gap_m"][-1, :, 1]) > 1.0
    if controller == "idm+filter":  # and the filter acted in them
        plain = run_cases(WORLD, cases, idm).series["power_w"]
        assert np.abs(batch.series["power_w"] - plain).max() > 1e4


@pytest.mark.parametrize("scenario", ["sine", "rhine", "platoon"])
def test_variants_are_reproducible_in_range_and_differ_by_seed(scenario: str) -> None:
    config = VariantConfig()
    first = draw_variants(scenario, 4, 5, WORLD, PROFILE, config)
    again = draw_variants(scenario, 4, 5, WORLD, PROFILE, config)
    other = draw_variants(scenario, 4, 6, WORLD, PROFILE, config)
    assert len(first.variants) == 4
    assert [v.parameters for v in first.variants] == [v.parameters for v in again.variants]
    assert [v.parameters for v in first.variants] != [v.parameters for v in other.variants]
    for variant in first.variants:
        p = variant.parameters
        assert p["direction"] in (-1, 1)
        low, high = config.platoon_gap_m if scenario == "platoon" else config.initial_gap_m
        assert low <= p["initial_gap_m"] <= high
        assert variant.case.initial_gap_m == p["initial_gap_m"]


def test_variants_drawn_once_run_as_variants_drawn_inside() -> None:
    """``select`` draws the suite's variants once for all policies: the same runs."""
    from ais_follow.validation.job import draw_variant_sets, run_variants

    idm = IDMController(WORLD.vessel, IDMParams())
    sets = draw_variant_sets(WORLD, PROFILE, ("sine", "platoon"), 1, 9)
    assert set(sets) == {"sine", "platoon"}
    inside, cases = run_variants([idm], WORLD, PROFILE, ("platoon",), 1, 9)
    given, given_cases = run_variants([idm], WORLD, PROFILE, ("platoon",), 1, 9, drawn=sets)
    pd.testing.assert_frame_equal(given, inside)
    pd.testing.assert_frame_equal(given_cases, cases)
    assert set(given["scenario"]) == {"platoon"}  # only the scenarios asked for
    assert len(given) == 5  # five followers of one variant


@pytest.mark.parametrize("scenario", ["sine", "rhine", "platoon"])
def test_a_study_case_batches_with_its_variants_and_runs_as_alone(scenario: str) -> None:
    """Its start speed and its leader's schedule take the variants' form, its run unchanged."""
    from ais_follow.validation.scenarios import study_case

    idm = IDMController(WORLD.vessel, IDMParams())
    case = short(study_case(scenario, PROFILE, WORLD.vessel.draught_m), 1500.0)
    variants = [
        short(v.case, 1500.0) for v in draw_variants(scenario, 2, 9, WORLD, PROFILE).variants
    ]
    batch = run_cases(WORLD, [case, *variants], idm)  # before: cannot be batched
    alone = run_cases(WORLD, case, idm)
    for name, values in alone.series.items():
        np.testing.assert_array_equal(batch.series[name][:, 0], values[:, 0], err_msg=name)
    if scenario == "rhine":  # one power level against the variants' two, padded: no jump
        assert np.ptp(batch.series["power_w"][1:, 0, 0]) == 0.0
    assert np.ptp(batch.series["gap_m"][-1, :, 1]) > 1.0  # the cases differ


def test_validate_runs_the_study_case_with_its_variants_as_it_runs_it_alone(
    tmp_path: Path,
) -> None:
    from ais_follow.validation.job import run_variants, validate

    idm = IDMController(WORLD.vessel, IDMParams())
    common = {"config": WORLD, "profile": PROFILE, "scenarios": ("platoon",), "seed": 9}
    with_variants = validate([idm], tmp_path / "with", variants=2, **common)
    alone = validate([idm], tmp_path / "alone", **common)
    pd.testing.assert_frame_equal(with_variants, alone)  # the study case's metrics, exactly
    for name in ("timeseries/platoon_idm.parquet",):
        pd.testing.assert_frame_equal(
            pd.read_parquet(tmp_path / "with" / name), pd.read_parquet(tmp_path / "alone" / name)
        )
    # and the variants' rows are those of the variants batched alone
    expected, cases = run_variants([idm], WORLD, PROFILE, ("platoon",), 2, 9)
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "with" / "variants.parquet"), expected)
    written = pd.read_csv(tmp_path / "with" / "variant_cases.csv")
    assert list(written["draw"]) == list(cases["draw"])
    assert not (tmp_path / "alone" / "variants.parquet").exists()


def test_variants_whose_leader_falls_below_the_floor_are_excluded_and_reported() -> None:
    # upstream (half the draws) the leader drops to 0.02 to 0.03 MW: it falls below 2 m/s
    drifting = VariantConfig(upstream_drop_power_w=(0.02e6, 0.03e6), max_excluded_share=1.0)
    drawn = draw_variants("platoon", 4, 3, WORLD, PROFILE, drifting)
    assert len(drawn.variants) == 4
    assert len(drawn.excluded) > 0
    assert (drawn.excluded["leader_min_speed_through_water_ms"] < 2.0).all()
    assert (drawn.excluded["direction"] == -1).all()
    # the accepted ones keep their leader above the floor
    leaders = run_cases(WORLD, [v.case for v in drawn.variants], None)
    assert leaders.series["speed_through_water_ms"][:, :, 0].min() >= 2.0 - 0.01
    with pytest.raises(ConfigError, match="excluded"):
        draw_variants("platoon", 4, 3, WORLD, PROFILE, replace(drifting, max_excluded_share=0.1))
    # a range that excludes every draw gives up with an error instead of drawing forever
    hopeless = replace(drifting, upstream_share=1.0)
    with pytest.raises(ConfigError, match="accepted"):
        draw_variants("platoon", 1, 3, WORLD, PROFILE, hopeless)


def test_variants_that_collide_even_at_zero_power_are_excluded_and_reported() -> None:
    # fast followers drawn close behind the sine leader (2 m/s through the water at the start)
    close = VariantConfig(
        initial_gap_m=(150.0, 900.0), start_speed_ms=(3.5, 4.5), max_excluded_share=1.0
    )
    drawn = draw_variants("sine", 6, 5, WORLD, PROFILE, close)
    assert len(drawn.variants) == 6
    excluded = drawn.excluded
    assert (excluded["excluded_reason"] == UNAVOIDABLE_COLLISION).sum() > 0
    unavoidable = excluded[excluded["excluded_reason"] == UNAVOIDABLE_COLLISION]
    assert (unavoidable["zero_power_min_gap_m"] < 0.0).all()
    # the accepted ones leave a gap at zero power; the same seed without the check draws the
    # excluded ones too (same draw numbers), and there the IDM collides on every one
    accepted = run_cases(WORLD, [v.case for v in drawn.variants], ZeroPower())
    assert accepted.series["gap_m"][:, :, 1].min() >= 0.0
    every = draw_variants(
        "sine",
        6 + len(excluded),
        5,
        WORLD,
        PROFILE,
        replace(close, exclude_unavoidable_collisions=False),
    )
    assert every.excluded.empty
    by_draw = {v.draw: v for v in every.variants}
    assert [v.draw for v in drawn.variants] == sorted(set(by_draw) - set(excluded["draw"]))
    cases = [by_draw[d].case for d in unavoidable["draw"]]
    idm = run_cases(WORLD, cases, IDMController(WORLD.vessel, IDMParams()))
    assert (idm.series["collided"][:, :, 1].max(axis=0) > 0).all()
    # and summary.md counts them by reason
    rows = [{"scenario": "sine", "draw": v.draw, "excluded": 0} for v in drawn.variants]
    table = pd.DataFrame(rows + [{**r, "excluded": 1} for r in excluded.to_dict("records")])
    overview = pd.DataFrame(
        {
            "scenario": ["sine"],
            "controller": ["idm"],
            "variants": [6],
            "collided": [0],
            "grounded": [0],
        }
    )
    text = variant_markdown(overview, table, 5)
    assert f"{len(unavoidable)} {UNAVOIDABLE_COLLISION}" in text


def test_variant_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="initial_gap_m"):
        VariantConfig(initial_gap_m=(900.0, 400.0))
    with pytest.raises(ConfigError, match="upstream_share"):
        VariantConfig(upstream_share=1.5)
    with pytest.raises(ConfigError, match="variants"):
        ValidateConfig(variants=-1)
    with pytest.raises(ConfigError, match="not 'ar1'"):
        draw_variants("ar1", 2, 0, WORLD, PROFILE)


def coasting_brute_force(state: FollowerState, horizon_s: float) -> float:
    """Both vessels coasting, the simulator's 1 s steps, river held: the smallest gap, m."""
    river = dynamics.RiverGeometry(
        *(
            np.full(2, float(a[0]))
            for a in (state.depth_below_keel_m, state.cross_section_m2, state.stream_ms)
        )
    )
    speeds = np.array([state.speed_ms[0], state.leader_speed_ms[0]])
    gap = lowest = float(state.gap_m[0])
    for _ in range(int(horizon_s)):
        new, _, _ = dynamics.step(WORLD.vessel, np.zeros(2), speeds, np.zeros(2), river, 1.0)
        gap += ((new[1] + speeds[1]) - (new[0] + speeds[0])) / 2.0
        lowest = min(lowest, gap)
        speeds = new
    return lowest


def follower(speed: float, leader: float, gap: float, stream: float = 0.5) -> FollowerState:
    one = np.ones(1)
    return FollowerState(
        one * speed, one * 0.5e6, one * gap, one * leader, one * 2.0, one * 1300.0, one * stream
    )


def test_coasting_prediction_matches_a_fine_integration() -> None:
    params = SafetyFilterParams()
    for speed, leader in ((5.0, 3.0), (4.0, 3.5), (6.0, 2.5), (3.0, 2.0), (6.0, 5.8)):
        state = follower(speed, leader, 800.0)
        predicted = coasting_min_gap(WORLD.vessel, state, params)[0]
        exact = coasting_brute_force(state, params.horizon_s)
        assert exact < 800.0 - 5.0  # a faster follower closes in
        # never much less safe than the fine integration; near the limit speed the 10 s
        # semi-implicit step slows the follower later, so it may be safer by up to ~70 m
        assert exact - 70.0 <= predicted <= exact + 0.06 * (800.0 - exact) + 3.0
    # not faster than its leader: the gap it has
    assert coasting_min_gap(WORLD.vessel, follower(3.0, 3.2, 400.0), params)[0] == 400.0


def test_filter_caps_power_by_the_predicted_gap() -> None:
    guarded = SafetyFilter(FullPower(), WORLD.vessel)
    assert guarded.name == "full+filter"
    far, close = follower(3.0, 3.0, 1000.0), follower(5.0, 3.0, 200.0)
    assert guarded(far)[0] == WORLD.vessel.p_max_w
    assert guarded(close)[0] == 0.0
    band = follower(3.0, 3.0, 225.0)  # halfway through the 150 m band above 150 m
    assert guarded(band)[0] == pytest.approx(0.5 * WORLD.vessel.p_max_w)


def test_filter_keeps_a_reckless_controller_off_a_leader_that_cuts_power() -> None:
    leader = Leader(power_w=power_schedule([(0.0, 0.6e6), (900.0, 0.02e6)]))
    case = ChainCase(SineRiver(stream_mean_ms=0.5), leader, 3000.0, 600.0, 3.5)
    alone = run_cases(WORLD, case, FullPower())
    guarded = run_cases(WORLD, case, SafetyFilter(FullPower(), WORLD.vessel))
    assert alone.series["collided"][:, 0, 1].any()
    assert not guarded.series["collided"][:, 0, 1].any()
    assert np.nanmin(guarded.series["gap_m"][:, 0, 1]) > 100.0


def test_filter_allows_for_a_leader_that_brakes_harder_than_coasting() -> None:
    # a prescribed leader slowing from 4.5 to 2 m/s through the water in 150 s
    schedule = smooth_steps([(0.0, 4.5), (600.0, 2.0)], 150.0)
    case = ChainCase(SineRiver(stream_mean_ms=0.5), Leader(schedule), 1500.0, 300.0, 5.0)
    guarded = SafetyFilter(FullPower(), WORLD.vessel)
    assert run_cases(WORLD, case, FullPower()).series["collided"][:, 0, 1].any()
    run = run_cases(WORLD, case, guarded)
    assert not run.series["collided"][:, 0, 1].any()
    # the estimate is of the leader's braking only, and forgotten between runs
    state = follower(3.0, 3.0, 1000.0)
    guarded.reset()
    assert guarded.leader_decel_ms2(state)[0] == 0.0
    slower = follower(3.0, 2.9, 1000.0)
    assert guarded.leader_decel_ms2(slower)[0] == pytest.approx(0.1)
    assert guarded.leader_decel_ms2(state)[0] == 0.0  # speeding up is not braking


def test_study_reward_scoring_reproduces_the_runs_own_reward() -> None:
    idm = IDMController(WORLD.vessel, IDMParams())
    run = run_cases(WORLD, short(sine_case(), 300.0), idm)
    f = run.frame(0)
    one = f[f["vessel"] == 1]
    again = scored_reward(
        WORLD.reward,
        one["gap_m"].to_numpy(),
        one["speed_through_water_ms"].to_numpy(),
        one["power_w"].to_numpy(),
        WORLD.dt_s,
        WORLD.vessel.p_max_w,
    )
    np.testing.assert_allclose(again, one["reward"], rtol=1e-12)
    ar1 = run_ar1(WORLD, idm, 3, 7)
    episode = ar1[ar1["episode"] == 0]
    again = scored_reward(
        WORLD.reward,
        episode["gap_m"].to_numpy(),
        episode["speed_through_water_ms"].to_numpy(),
        episode["power_w"].to_numpy(),
        WORLD.dt_s,
        WORLD.vessel.p_max_w,
        initial_power_w=0.0,
    )
    np.testing.assert_allclose(again, episode["reward"], rtol=1e-12)
    # the study's reward weighs comfort at 0.0004, not the training 0.5
    study = study_reward(WORLD.reward)
    assert (study.beta, study.mu, study.sigma) == (0.0004, WORLD.reward.mu, WORLD.reward.sigma)


def test_cli_variants_and_filter(tmp_path: Path) -> None:
    out = tmp_path / "report"
    # the filter's rule from the config: a margin above the platoon's start gaps (200 to
    # 400 m) and a coarser prediction step (30 s: a third of the default's work)
    settings = tmp_path / "validate.toml"
    settings.write_text("[filter_rule]\nmin_gap_m = 400.0\nstep_s = 30.0\n")
    result = CliRunner().invoke(
        app,
        [
            *("validate", "--controllers", "idm", "--scenarios", "platoon"),
            *("--variants", "2", "--seed", "4", "--safety-filter", "--config", str(settings)),
            *("--out", str(out), "--quiet"),
        ],
    )
    assert result.exit_code == 0, result.output
    from ais_follow.configs import load_config

    recorded = load_config(ValidateConfig, out / "validate.toml")  # the run repeats with it
    assert recorded.filter_rule == SafetyFilterParams(min_gap_m=400.0, step_s=30.0)
    summary = pd.read_csv(out / "variant_summary.csv")
    assert list(summary["controller"]) == ["idm", "idm+filter"]
    assert (summary["variants"] == 2).all()
    per_variant = pd.read_parquet(out / "variants.parquet")
    assert set(per_variant["follower"]) == {1, 2, 3, 4, 5}
    assert per_variant["mean_study_reward"].notna().all()
    cases = pd.read_csv(out / "variant_cases.csv")
    assert (cases["excluded"] == 0).sum() == 2
    # the exclusion columns are there when nothing is excluded, empty: one schema for all reports
    from ais_follow.validation.variants import EXCLUSION_COLUMNS

    assert set(EXCLUSION_COLUMNS) <= set(cases.columns)
    assert cases[list(EXCLUSION_COLUMNS)].isna().all().all()
    metrics = pd.read_csv(out / "metrics.csv")
    assert set(metrics["controller"]) == {"idm", "idm+filter"}
    assert "## variants" in (out / "summary.md").read_text()
    # behind that margin the filter holds every follower near its start gap, where the IDM
    # closes in: the rule reached the filter
    for table in (metrics, per_variant):
        least = table.groupby("controller")["min_gap_m"].min()
        assert least["idm+filter"] > least["idm"] + 25.0, least


def test_the_filter_rule_loads_from_the_validate_config(tmp_path: Path) -> None:
    from ais_follow.configs import load_config

    path = tmp_path / "validate.toml"
    path.write_text("safety_filter = true\n\n[filter_rule]\nband_m = 80\nhorizon_s = 600\n")
    settings = load_config(ValidateConfig, path)
    assert settings.filter_rule == SafetyFilterParams(band_m=80.0, horizon_s=600.0)
    assert ValidateConfig().filter_rule == SafetyFilterParams()  # the defaults, stated once
    for text, key in (
        ("[filter_rule]\nmin_gap = 100\n", r"filter_rule: unknown key\(s\) \[.min_gap.\]"),
        ("[filter_rule]\nstep_s = 400\n", "step_s"),  # longer than the horizon
        ("[filter_rule]\nband_m = -1\n", "band_m"),
    ):
        path.write_text(text)
        with pytest.raises(ConfigError, match=key):
            load_config(ValidateConfig, path)
    # the filter is called once a step of the world: another call step is refused by name
    path.write_text("[filter_rule]\ncontrol_step_s = 2.0\n")
    out = tmp_path / "report"
    result = CliRunner().invoke(
        app,
        [
            *("validate", "--controllers", "idm", "--scenarios", "ar1", "--episodes", "1"),
            *("--safety-filter", "--config", str(path), "--out", str(out), "--quiet"),
        ],
    )
    assert result.exit_code != 0
    assert "filter_rule.control_step_s" in result.output
    assert not out.exists()


def test_the_library_builds_the_named_controllers_and_checks_the_filter_step() -> None:
    actor = _shipped_controller().actor
    every = ValidateConfig(controllers=("rl", "idm", "idm_bounded", "guard"), safety_filter=True)
    chosen = chosen_controllers(every, WORLD, actor)
    names = [controller.name for controller in chosen]
    assert names == [
        *("rl", "idm", "idm_bounded", "guard"),
        *("rl+filter", "idm+filter", "idm_bounded+filter", "guard+filter"),
    ]
    # each filter wraps its own controller, with the settings' rule and the world's vessel
    rule = SafetyFilterParams(min_gap_m=321.0)
    wrapped = chosen_controllers(replace(every, filter_rule=rule), WORLD, actor)[4:]
    assert [f.controller.name for f in wrapped] == names[:4]
    assert all(f.params == rule and f.vessel == WORLD.vessel for f in wrapped)
    # the IDM's time gap is the scoring reward's mode unless the settings give one
    idm = chosen_controllers(ValidateConfig(controllers=("idm",)), WORLD, None)
    assert [c.name for c in idm] == ["idm"]
    assert idm[0].params.time_gap_s == pytest.approx(WORLD.reward.mode_s)
    given = ValidateConfig(controllers=("idm",), idm_time_gap_s=42.0)
    assert chosen_controllers(given, WORLD, None)[0].params.time_gap_s == 42.0
    with pytest.raises(ConfigError, match=r"\['guard', 'rl'\] need a policy"):
        chosen_controllers(ValidateConfig(controllers=("rl", "idm", "guard")), WORLD, None)
    off_step = replace(every, filter_rule=SafetyFilterParams(control_step_s=2.0))
    with pytest.raises(ConfigError, match=r"control_step_s is 2\.0 s.*steps every 1\.0 s"):
        chosen_controllers(off_step, WORLD, actor)
    # without the filter its rule is not checked: it is not used
    assert len(chosen_controllers(replace(off_step, safety_filter=False), WORLD, actor)) == 4


def test_variant_ranges_load_from_the_validate_config(tmp_path: Path) -> None:
    from ais_follow.configs import load_config

    path = tmp_path / "validate.toml"
    path.write_text("variants = 3\n\n[variant_ranges]\ninitial_gap_m = [500, 520]\n")
    settings = load_config(ValidateConfig, path)
    assert settings.variants == 3
    assert settings.variant_ranges.initial_gap_m == (500.0, 520.0)
    drawn = draw_variants("sine", 3, 1, WORLD, PROFILE, settings.variant_ranges)
    assert all(500.0 <= v.parameters["initial_gap_m"] <= 520.0 for v in drawn.variants)
    path.write_text("[variant_ranges]\ngap_m = [500, 520]\n")
    with pytest.raises(ConfigError, match="gap_m"):
        load_config(ValidateConfig, path)
    path.write_text("[variant_ranges]\ninitial_gap_m = [600, 500]\n")
    with pytest.raises(ConfigError, match="initial_gap_m"):
        load_config(ValidateConfig, path)
