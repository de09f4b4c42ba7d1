"""The coast gap (issue 17): its physics, its observation, its shaping, and the selection suite.

Pure functions, no gymnasium except where the SB3 wrapper is checked against the formula.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from aisfollow_cli.main import app
from typer.testing import CliRunner

from ais_follow.errors import ConfigError
from ais_follow.rl.config import ShapingConfig
from ais_follow.rl.shaping import shaped_reward
from ais_follow.sim import dynamics
from ais_follow.sim.observation import (
    COAST_GAP,
    STUDY_OBSERVATIONS,
    TIME_GAP,
    FollowerState,
    ObservationSpec,
    coast_gap_m,
)
from ais_follow.sim.simulator import EnvConfig, sensed_after_step
from ais_follow.validation import selection

VESSEL = dynamics.VesselParams()


def integrated_closing_m(u_0: float, u_l: float, river: dynamics.RiverGeometry) -> float:
    """Distance closed by a coasting follower on a leader at ``u_l``, by 0.1 s steps of step()."""
    stream = float(river.stream_ms[0])
    speed, position, closed, dt = np.array([u_0 + stream]), np.zeros(1), 0.0, 0.1
    while speed[0] - stream > u_l:
        new, position, _ = dynamics.step(VESSEL, np.zeros(1), speed, position, river, dt)
        closed += ((new[0] + speed[0]) / 2 - (u_l + stream)) * dt
        speed = new
    return closed


@pytest.mark.parametrize(
    ("depth", "area", "stream", "u_0", "u_l"),
    [
        (3.0, 1500.0, 0.0, 5.5, 2.0),  # near the limit speed: the barrier decelerates too
        (3.0, 1500.0, 0.0, 4.0, 2.5),
        (1.0, 800.0, -1.0, 4.0, 2.5),  # shallow, narrow, against the stream
        (2.0, 1200.0, 1.0, 3.0, 2.2),
        (0.8, 600.0, 0.5, 4.0, 2.5),
    ],
)
def test_closing_distance_matches_an_integration_of_the_dynamics(
    depth: float, area: float, stream: float, u_0: float, u_l: float
) -> None:
    river = dynamics.RiverGeometry(np.array([depth]), np.array([area]), np.array([stream]))
    closed = dynamics.coasting_closing_m(
        VESSEL, np.array([u_0 + stream]), np.array([u_l + stream]), river
    )[0]
    expected = integrated_closing_m(u_0, u_l, river)
    assert expected > 10.0
    assert closed == pytest.approx(expected, rel=0.01)


def integrated_closing_behind_coasting_leader_m(
    u_0: float, u_l: float, u_floor: float, river: dynamics.RiverGeometry
) -> float:
    """The same with the leader coasting too, held at ``u_floor`` through the water once there."""
    stream = float(river.stream_ms[0])
    speeds, positions = np.array([u_0, u_l]) + stream, np.zeros(2)
    closed, dt = 0.0, 0.1
    rivers = dynamics.RiverGeometry(*(np.repeat(a, 2) for a in dynamics.river_arrays(river)))
    while speeds[0] > speeds[1]:
        new, positions, _ = dynamics.step(VESSEL, np.zeros(2), speeds, positions, rivers, dt)
        new[1] = max(new[1], min(speeds[1], u_floor + stream))
        closed += ((new[0] + speeds[0]) - (new[1] + speeds[1])) / 2 * dt
        speeds = new
    return closed


@pytest.mark.parametrize(
    ("depth", "area", "stream", "u_0", "u_l", "u_floor"),
    [
        (3.0, 1500.0, 0.0, 5.0, 4.0, 2.0),
        (3.0, 1500.0, 0.0, 4.5, 3.5, 3.0),
        (1.0, 800.0, -1.0, 4.0, 3.0, 2.0),  # shallow, narrow, against the stream
        (2.0, 1200.0, 1.0, 4.4, 3.4, 2.0),
        (2.0, 1200.0, 1.0, 4.0, 2.5, 3.0),  # a leader below the floor holds its speed
    ],
)
def test_closing_behind_a_coasting_leader_matches_an_integration_of_both(
    depth: float, area: float, stream: float, u_0: float, u_l: float, u_floor: float
) -> None:
    river = dynamics.RiverGeometry(np.array([depth]), np.array([area]), np.array([stream]))
    speeds = (np.array([u_0 + stream]), np.array([u_l + stream]))
    closed = dynamics.coasting_closing_m(VESSEL, *speeds, river, leader_floor_ms=u_floor)[0]
    expected = integrated_closing_behind_coasting_leader_m(u_0, u_l, u_floor, river)
    held = dynamics.coasting_closing_m(VESSEL, *speeds, river)[0]
    assert expected > 10.0
    assert closed == pytest.approx(expected, rel=0.02)
    if u_l > u_floor:
        assert closed > 1.2 * held  # a leader that coasts too is closed on for longer
    else:
        assert closed == pytest.approx(held, rel=1e-12)


def test_followers_at_the_leaders_speed_close_nothing_on_a_coasting_leader() -> None:
    river = dynamics.RiverGeometry(np.full(3, 2.0), np.full(3, 1200.0), np.array([-1.0, 0, 1]))
    speed = np.array([2.5, 4.0, 5.0])
    closed = dynamics.coasting_closing_m(VESSEL, speed, speed, river, leader_floor_ms=2.0)
    assert np.all(closed == 0.0)


def test_no_closing_distance_where_the_follower_is_not_faster() -> None:
    river = dynamics.RiverGeometry(np.full(3, 3.0), np.full(3, 1500.0), np.zeros(3))
    closed = dynamics.coasting_closing_m(
        VESSEL, np.array([3.0, 3.0, 3.5]), np.array([3.0, 4.0, 3.0]), river
    )
    assert closed[0] == closed[1] == 0.0
    assert closed[2] > 0.0


def follower(gap_m: float, speed_ms: float, leader_ms: float) -> FollowerState:
    one = np.ones(1)
    return FollowerState(
        speed_ms * one, 0 * one, gap_m * one, leader_ms * one, 3.0 * one, 1500.0 * one, 0 * one
    )


def test_the_coast_gap_observation_is_the_gap_less_the_closing_distance() -> None:
    spec = ObservationSpec.from_env(
        EnvConfig(time_gap_observation=True, coast_gap_observation=True)
    )
    assert spec.names == (*STUDY_OBSERVATIONS, TIME_GAP, COAST_GAP)
    state = follower(500.0, 5.0, 3.0)
    river = dynamics.RiverGeometry(
        state.depth_below_keel_m, state.cross_section_m2, state.stream_ms
    )
    closing = dynamics.coasting_closing_m(VESSEL, state.speed_ms, state.leader_speed_ms, river)
    assert coast_gap_m(VESSEL, state)[0] == pytest.approx(500.0 - closing[0])
    obs = spec.build(state)
    assert obs.shape == (1, 9)
    assert obs[0, -1] == pytest.approx((500.0 - closing[0]) / spec.g_scale_m, rel=1e-6)
    # the same state closing faster has a smaller coast gap
    assert spec.build(follower(500.0, 5.5, 3.0))[0, -1] < obs[0, -1]


def test_the_coast_gap_spec_round_trips_through_json_with_its_vessel() -> None:
    heavy = replace(VESSEL, mass_kg=4.0e6)
    spec = ObservationSpec.from_env(EnvConfig(vessel=heavy, coast_gap_observation=True))
    block = spec.to_json()
    assert block["names"][-1] == COAST_GAP
    assert block["vessel"]["mass_kg"] == 4.0e6
    again = ObservationSpec.from_json(block, "policy.json")
    assert again == spec
    state = follower(400.0, 5.0, 3.0)
    np.testing.assert_array_equal(again.build(state), spec.build(state))
    # a heavier follower coasts further: the coast gap is its own vessel's
    light = ObservationSpec.from_env(EnvConfig(coast_gap_observation=True))
    assert spec.build(state)[0, -1] < light.build(state)[0, -1]


def test_bad_coast_gap_specs_are_errors() -> None:
    base = ObservationSpec.from_env(
        EnvConfig(time_gap_observation=True, coast_gap_observation=True)
    )
    with pytest.raises(ConfigError, match="in that order"):
        replace(base, names=(*STUDY_OBSERVATIONS, COAST_GAP, TIME_GAP))
    with pytest.raises(ConfigError, match="needs the follower's vessel"):
        replace(base, vessel=None)
    block = base.to_json()
    block["vessel"] = {"mass": 1.0}
    with pytest.raises(ConfigError, match=r"policy\.json: 'observation' needs"):
        ObservationSpec.from_json(block, "policy.json")


def test_the_coast_gap_penalty_ramps_from_the_margin_to_zero() -> None:
    shaping = ShapingConfig(
        reward_scale=100.0, collision_penalty=50.0, coast_gap_margin_m=300.0, coast_gap_penalty=2.0
    )
    gaps = np.array([1000.0, 300.0, 150.0, 0.0, -50.0])
    one = np.ones_like(gaps)
    state = FollowerState(3.0 * one, 0 * one, gaps, 3.0 * one, 3 * one, 1500 * one, 0 * one)
    reward = np.full(5, 0.002)
    unsafe = np.array([False, False, False, False, True])
    shaped = shaped_reward(shaping, VESSEL, reward, unsafe, state)
    np.testing.assert_allclose(shaped, [0.2, 0.2, 0.2 - 1.0, 0.2 - 2.0, 0.2 - 50.0 - 2.0])
    plain = shaped_reward(ShapingConfig(reward_scale=100.0), VESSEL, reward, unsafe, state)
    np.testing.assert_allclose(plain, 0.2)


def test_a_closing_share_widens_the_margin_only_on_an_approach() -> None:
    from ais_follow.sim.dynamics import coasting_closing_m

    shaping = ShapingConfig(
        coast_gap_margin_m=150.0, coast_gap_penalty=1.0, coast_gap_closing_share=1.0
    )
    one = np.ones(4)
    gaps = np.array([200.0, 200.0, 300.0, 100.0])
    speeds = np.array([3.0, 4.5, 4.5, 3.0])  # the leader at 3 m/s: steady, closing, closing, steady
    state = FollowerState(speeds, 0 * one, gaps, 3.0 * one, 3 * one, 1500 * one, 0 * one)
    shaped = shaped_reward(shaping, VESSEL, np.zeros(4), np.zeros(4, bool), state)
    closing = coasting_closing_m(VESSEL, speeds, 3.0 * one, state.river)
    assert closing[0] == 0
    assert closing[1] > 50  # 1.5 m/s faster: tens of metres in shallow water
    margin = 150.0 + closing
    expected = -np.clip((margin - (gaps - closing)) / margin, 0, 1)
    np.testing.assert_allclose(shaped, expected)
    assert shaped[0] == 0  # steady following: the fixed margin only
    assert shaped[3] == pytest.approx(-50 / 150)
    assert shaped[1] < shaped[2] < 0  # an approach pays for want of room, less from farther
    fixed = ShapingConfig(coast_gap_margin_m=150.0, coast_gap_penalty=1.0)
    assert shaped_reward(fixed, VESSEL, np.zeros(4), np.zeros(4, bool), state)[2] == 0


def test_the_power_rate_term_ramps_from_the_limit_to_twice_it() -> None:
    shaping = ShapingConfig(
        reward_scale=10.0, power_rate_limit_w_s=10_000.0, power_rate_penalty=0.5
    )
    rates = np.array([0.0, 10_000.0, -15_000.0, 20_000.0, 90_000.0])
    one = np.ones_like(rates)
    state = FollowerState(3.0 * one, 0 * one, 500 * one, 3.0 * one, 3 * one, 1500 * one, 0 * one)
    reward = np.full(5, 0.002)
    shaped = shaped_reward(shaping, VESSEL, reward, np.zeros(5, bool), state, rates)
    # free up to the limit in either direction, then linear, full from twice the limit on
    np.testing.assert_allclose(shaped, [0.02, 0.02, 0.02 - 0.25, 0.02 - 0.5, 0.02 - 0.5])
    with pytest.raises(ValueError, match="power_rate_w_s"):
        shaped_reward(shaping, VESSEL, reward, np.zeros(5, bool), state)
    # off by default: the rate is not needed
    plain = shaped_reward(
        ShapingConfig(reward_scale=10.0), VESSEL, reward, np.zeros(5, bool), state
    )
    np.testing.assert_allclose(plain, 0.02)


def test_the_step_reports_the_power_rate_it_scores() -> None:
    from ais_follow.sim.simulator import draw_reset, draw_step, reset_batch, step_batch

    config = EnvConfig()
    state = reset_batch(config, draw_reset(np.random.default_rng(0), 6))
    action = np.linspace(0.0, 1.0, 6)
    after, info = step_batch(config, state, action, draw_step(np.random.default_rng(1), 6))
    expected = (action * config.vessel.p_max_w - state.power_w) / config.dt_s
    np.testing.assert_allclose(info["power_rate_w_s"], expected)
    np.testing.assert_allclose(after.power_w, action * config.vessel.p_max_w)


def test_shaping_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="set together"):
        ShapingConfig(coast_gap_margin_m=300.0)
    with pytest.raises(ConfigError, match="non-negative"):
        ShapingConfig(coast_gap_margin_m=-1.0, coast_gap_penalty=1.0)
    with pytest.raises(ConfigError, match="reward_scale must be positive"):
        ShapingConfig(reward_scale=0.0)
    with pytest.raises(ConfigError, match="needs the coast-gap penalty"):
        ShapingConfig(coast_gap_closing_share=1.0)
    with pytest.raises(ConfigError, match="power_rate_penalty and power_rate_limit_w_s"):
        ShapingConfig(power_rate_penalty=1.0)


def test_the_sb3_wrapper_learns_from_the_shared_shaping() -> None:
    pytest.importorskip("stable_baselines3")
    from ais_follow.rl.sb3_backend import ShapedReward
    from ais_follow.sim.env import VesselFollowingEnv

    config = EnvConfig(coast_gap_observation=True, initial_gap_m=150.0)
    shaping = ShapingConfig(reward_scale=10.0, coast_gap_margin_m=400.0, coast_gap_penalty=3.0)
    env = ShapedReward(VesselFollowingEnv(config, backend="numpy"), shaping)
    env.reset(seed=3)
    _, shaped, _, _, info = env.step(np.array([1.0]))
    state = sensed_after_step(info)
    expected = 10.0 * info["reward"] - 3.0 * np.clip(
        (400.0 - coast_gap_m(VESSEL, state)) / 400.0, 0, 1
    )
    assert shaped == pytest.approx(float(expected[0]))
    assert shaped < 10.0 * info["reward"]  # 150 m is inside the margin
    # and the power-rate term from the step's own power rate
    rated = ShapingConfig(reward_scale=10.0, power_rate_limit_w_s=1_000.0, power_rate_penalty=2.0)
    env = ShapedReward(VesselFollowingEnv(config, backend="numpy"), rated)
    env.reset(seed=3)
    _, shaped, _, _, info = env.step(np.array([1.0]))
    excess = np.clip((abs(info["power_rate_w_s"]) - 1_000.0) / 1_000.0, 0, 1)
    assert excess > 0  # full power from the initial power: a fast change
    assert shaped == pytest.approx(10.0 * info["reward"] - 2.0 * excess)


def test_selection_counts_unsafe_runs_and_ranks_by_gap_then_comfort_then_reward() -> None:
    from ais_follow.validation.selection import SelectionConfig, rank, summarise_suite

    rows = pd.DataFrame(
        {
            "scenario": ["ar1", "ar1", "sine", "platoon", "platoon", "sine_variants"]
            + 2 * ["replay"],
            "episode": [0, 1, np.nan, np.nan, np.nan, np.nan, np.nan, np.nan],
            "variant": [np.nan] * 5 + [3, np.nan, np.nan],
            "replay_event": [np.nan] * 6 + [16, 5],
            "follower": [1, 1, 1, 1, 2, 1, 1, 1],
            "collided": [1, 0, 0, 1, 1, 0, 0, 0],
            "grounded": [0, 0, 0, 0, 0, 1, 0, 0],
            "min_gap_m": [-5.0, 120.0, 300.0, -2.0, -1.0, 80.0, 500.0, 200.0],
            "min_speed_ms": [-6.0, 2.0, 2.0, 2.0, 2.0, 2.0, -3.4, 3.0],
            "rms_power_rate_w_s": [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 10.0, 10.0],
            "mean_study_reward": [0.001, 0.003, 0.002, 0.002, 0.002, 0.002, 0.002, 0.002],
            "settled_gap_m": [1.0, 1.0, 210.0, 1.0, 1.0, 1.0, 1.0, 1.0],
            "string_stability_ratio": [np.nan, np.nan, np.nan, 0.9, 1.2] + [np.nan] * 3,
            "string_stability_ptp_ratio": [np.nan, np.nan, np.nan, 0.8, 1.1] + [np.nan] * 3,
            "mean_gap_m": [np.nan] * 6 + [3000.0, 400.0],
            "recorded_mean_gap_m": [np.nan] * 6 + [1500.0, 500.0],
        }
    )
    summary = summarise_suite(rows)
    # runs: two episodes, the sine case, the platoon case (two followers), one variant and
    # two replays
    assert summary["runs"] == 7
    assert summary["unsafe_runs"] == 3
    assert summary["worst_min_gap_m"] == -5.0
    assert summary["min_speed_ms"] == -6.0
    # the gate's: outside the AR(1) episodes (a replay), where a stream that outruns the
    # vessel at full power does not drive every follower back
    assert summary["min_speed_outside_ar1_ms"] == -3.4
    assert summary["unsafe_ar1_runs"] == 1
    assert summary["max_replay_gap_ratio"] == 2.0
    assert summary["ar1_mean_study_reward"] == pytest.approx(0.002)
    assert summary["sine_settled_gap_m"] == 210.0
    assert np.isnan(summary["rhine_settled_gap_m"])  # no Rhine case in these rows
    assert summary["max_string_stability_ratio"] == 1.2
    config = SelectionConfig(gap_floor_m=150.0, max_rms_power_rate_w_s=1000.0)
    columns = ["policy", "unsafe_runs", "worst_min_gap_m", "max_rms_power_rate_w_s"]
    table = pd.DataFrame(
        [
            ("close", 0, 40.0, 10.0, 9.0),
            ("grounded", 1, 900.0, 10.0, 9.0),
            ("safe_rough", 0, 400.0, 5000.0, 9.0),
            ("safe_low", 0, 900.0, 10.0, 1.0),
            ("safe_high", 0, 160.0, 10.0, 2.0),
        ],
        columns=[*columns, "ar1_mean_study_reward"],
    )
    order = rank(table, config)["policy"].tolist()
    assert order == ["safe_high", "safe_low", "safe_rough", "close", "grounded"]
    # against an IDM earning 4: safe_low (1.0 < 0.75 x 4) and safe_high (2.0) do not follow
    ranked = rank(table, config, idm_reward=4.0)
    assert ranked["policy"].tolist() == ["safe_rough", "close", "grounded", "safe_high", "safe_low"]
    assert ranked["follows"].tolist() == [True, True, True, False, False]
    # a follower drifting backwards outside AR(1) does not follow, whatever its AR(1) reward
    drifting = table.assign(min_speed_outside_ar1_ms=[0.5, 0.5, -0.1, 0.5, 0.5])
    ranked = rank(drifting, config)
    assert ranked["policy"].tolist()[-1] == "safe_rough"
    assert ranked["follows"].tolist() == [True] * 4 + [False]
    # in AR(1) episodes alone, it still follows
    in_ar1 = table.assign(min_speed_ms=-0.1, min_speed_outside_ar1_ms=0.5)
    assert rank(in_ar1, config)["follows"].all()
    # both gates: safe_low and safe_high earn too little, safe_rough drifts
    both = rank(drifting, config, idm_reward=4.0)
    assert both["follows"].tolist() == [True, True, False, False, False]
    assert both["policy"].tolist()[:2] == ["close", "grounded"]
    # one that settles far behind in the sine or the Rhine case does not follow either
    lagging = table.assign(
        sine_settled_gap_m=[300.0, 300.0, 300.0, 300.0, 1500.0],
        rhine_settled_gap_m=[400.0, 400.0, 400.0, 6000.0, np.nan],
    )
    ranked = rank(lagging, config)
    assert ranked["policy"].tolist()[-2:] == ["safe_high", "safe_low"]
    assert ranked["follows"].tolist() == [True, True, True, False, False]
    assert rank(lagging, SelectionConfig(max_settled_gap_m=2000.0))["follows"].sum() == 4
    with pytest.raises(ConfigError, match="max_settled_gap_m"):
        SelectionConfig(max_settled_gap_m=0.0)
    strict = SelectionConfig(min_speed_over_ground_ms=1.0)
    assert not rank(drifting, strict)["follows"].any()


def _ar1_rows(rewards: np.ndarray, unsafe: set[int], close: set[int]) -> pd.DataFrame:
    """Suite metrics rows of AR(1) episodes: ``unsafe`` collide, ``close`` come within 50 m."""
    episodes = np.arange(len(rewards))
    return pd.DataFrame(
        {
            "scenario": "ar1",
            "episode": episodes,
            "collided": [int(e in unsafe) for e in episodes],
            "grounded": 0,
            "min_gap_m": [50.0 if e in close else 300.0 for e in episodes],
            "rms_power_rate_w_s": 2000.0,
            "mean_study_reward": rewards,
        }
    )


def test_the_suite_pass_chance_is_the_chance_of_a_fresh_set_of_its_episodes() -> None:
    from ais_follow.validation.config import ChanceConfig
    from ais_follow.validation.pass_chance import chance_of_none
    from ais_follow.validation.selection import suite_pass_chance
    from ais_follow.validation.targets import TargetConfig

    targets = TargetConfig(ar1_batches=2, ar1_batch_episodes=5)
    chance = ChanceConfig(draws=4000, resamples=20, resample_draws=100)
    idm = _ar1_rows(np.full(40, 0.002), unsafe={3}, close=set())
    ahead = _ar1_rows(np.full(40, 0.003), unsafe={3, 17}, close={8, 21, 30})
    chances = suite_pass_chance(ahead, idm, targets, chance)
    # single-episode targets: the exact chance that 10 distinct episodes of 40 hold none
    assert chances["chance_ar1_safe"] == pytest.approx(chance_of_none(2, 40, 10))
    assert chances["chance_ar1_min_gap"] == pytest.approx(chance_of_none(3, 40, 10))
    assert chances["chance_ar1_rms_power_rate"] == 1.0
    assert chances["chance_ar1_reward"] == 1.0  # ahead of the IDM in every episode
    # together: none of the 5 failing episodes in the set (drawn, within 4 SE)
    exact = chance_of_none(5, 40, 10)
    assert abs(chances["chance_ar1_all"] - exact) < 4 * np.sqrt(exact * (1 - exact) / 4000)
    assert (
        chances["chance_ar1_all_low"] <= chances["chance_ar1_all"] <= chances["chance_ar1_all_high"]
    )
    # behind the IDM in every episode: no batch reaches its reward, so no set passes
    behind = _ar1_rows(np.full(40, 0.001), unsafe=set(), close=set())
    assert suite_pass_chance(behind, idm, targets, chance)["chance_ar1_reward"] == 0.0
    assert suite_pass_chance(behind, idm, targets, chance)["chance_ar1_all"] == 0.0
    # the IDM against itself ties in every batch, and a tie passes
    assert suite_pass_chance(idm, idm, targets, chance)["chance_ar1_reward"] == 1.0
    # the suite's other scenarios are not AR(1) episodes
    with_cases = pd.concat([ahead, ahead.head(1).assign(scenario="sine", episode=np.nan)])
    assert suite_pass_chance(with_cases, idm, targets, chance) == chances
    # fewer episodes than one set: no chance
    assert suite_pass_chance(ahead.head(9), idm.head(9), targets, chance) == {}
    with pytest.raises(ConfigError, match="AR\\(1\\) episodes are not the policy's"):
        suite_pass_chance(ahead, idm.head(39), targets, chance)


def test_ranking_by_the_pass_chance_puts_the_cases_first_then_the_chance() -> None:
    from ais_follow.validation.selection import SelectionConfig, rank

    table = pd.DataFrame(
        [
            # policy, unsafe runs, of them AR(1), worst gap, RMS, reward, chance
            ("many_ar1", 3, 3, 40.0, 10.0, 9.0, 0.5),
            ("few_ar1", 1, 1, 60.0, 10.0, 9.0, 0.2),
            ("case_unsafe", 1, 0, 60.0, 10.0, 9.0, 0.9),
            ("best_tie_gap", 0, 0, 200.0, 10.0, 1.0, 0.5),
        ],
        columns=[
            "policy",
            "unsafe_runs",
            "unsafe_ar1_runs",
            "worst_min_gap_m",
            "max_rms_power_rate_w_s",
            "ar1_mean_study_reward",
            "chance_ar1_all",
        ],
    )
    by_gap = rank(table, SelectionConfig())["policy"].tolist()
    assert by_gap == ["best_tie_gap", "few_ar1", "case_unsafe", "many_ar1"]
    by_chance = rank(table, SelectionConfig(rank_by="pass_chance"))["policy"].tolist()
    # an unsafe case is checked once by the Done-when: it ranks after every AR(1) failure;
    # at the same chance, the gap band decides
    assert by_chance == ["best_tie_gap", "many_ar1", "few_ar1", "case_unsafe"]
    with pytest.raises(ConfigError, match="chance_ar1_all"):
        rank(table.drop(columns="chance_ar1_all"), SelectionConfig(rank_by="pass_chance"))
    with pytest.raises(ConfigError, match="rank_by must be one of worst_min_gap, pass_chance"):
        SelectionConfig(rank_by="chance")


def test_the_selection_seed_is_not_the_report_seed() -> None:
    from ais_follow.validation.config import ValidateConfig
    from ais_follow.validation.selection import SelectionConfig

    assert SelectionConfig().seed != ValidateConfig().seed


def _short_events(path: Path) -> None:
    """Two 700 s recorded pairs, one each way, on the bundled profile (km 540 to 550)."""
    t = np.arange(0.0, 701.0, 10.0)
    frames = []
    for event, direction, sign in ((1, "upstream", -1.0), (2, "downstream", 1.0)):
        gap = 400.0 + 0.1 * t
        frames.append(
            pd.DataFrame(
                {
                    "event_id": event,
                    "time": pd.Timestamp("2024-05-01T08:00:00Z") + pd.to_timedelta(t, unit="s"),
                    "follower_id": "F",
                    "leader_id": "L",
                    "direction": direction,
                    "km": 545.0 + sign * 3.0 * t / 1000.0,
                    "offset_m": 20.0,
                    "gap_m": gap,
                    "time_gap_s": gap / 3.0,
                    "follower_speed_ms": 3.0,
                    "leader_speed_ms": 3.1,
                }
            )
        )
    pd.concat(frames, ignore_index=True).to_parquet(path)


def test_select_ranks_policy_folders_and_writes_its_tables(tmp_path: Path) -> None:
    import shutil

    from aisfollow_cli.main import app
    from typer.testing import CliRunner

    from ais_follow.resources import bundled
    from ais_follow.validation.selection import IDM_REFERENCE, SelectionConfig, idm_ar1_reward

    # a policy without a coast guard: the suite and its ranking are the same, and its runs
    # take a third or less of the shipped policy's (whose guard the validate tests cover)
    policy = bundled("models/ddpg_paper")
    copy = tmp_path / "copy"
    shutil.copytree(policy, copy, ignore=shutil.ignore_patterns("tensorboard"))
    out = tmp_path / "select"
    events = tmp_path / "events.parquet"
    _short_events(events)
    # a set of one batch of two of the suite's three AR(1) episodes, for the pass chance
    (tmp_path / "targets.toml").write_text("ar1_batches = 1\nar1_batch_episodes = 2\n")
    (tmp_path / "chance.toml").write_text("draws = 300\nresamples = 10\nresample_draws = 50\n")
    chance_args = [
        "--targets-config",
        str(tmp_path / "targets.toml"),
        "--chance-config",
        str(tmp_path / "chance.toml"),
    ]
    args = [
        "select",
        str(policy),
        str(copy),
        "--episodes",
        "3",
        "--variants",
        "1",
        "--workers",
        "2",
        "--replays-per-direction",
        "1",
        "--events",
        str(events),
    ]
    result = CliRunner().invoke(
        app, [*args, *chance_args, "--with-idm", "--out", str(out), "--quiet"]
    )
    assert result.exit_code == 0, result.output
    ranked = pd.read_csv(out / "selection.csv")
    # each row's chance that a fresh set (2 of the 3 episodes) passes the AR(1) targets
    from ais_follow.validation.pass_chance import chance_of_none

    suite_rows = pd.read_parquet(out / "suite_metrics.parquet")
    for _, row in ranked.iterrows():
        ar1 = suite_rows[
            (suite_rows["policy"] == row["policy"]) & (suite_rows["scenario"] == "ar1")
        ]
        unsafe = int(((ar1["collided"] > 0) | (ar1["grounded"] > 0)).sum())
        assert row["chance_ar1_safe"] == pytest.approx(chance_of_none(unsafe, 3, 2))
        assert 0.0 <= row["chance_ar1_all"] <= min(row["chance_ar1_safe"], row["chance_ar1_reward"])
    assert ranked.loc[ranked["reference"], "chance_ar1_reward"].iloc[0] == 1.0  # ties itself
    # the IDM is screened beside them as a reference row, on the same episodes
    idm = ranked[ranked["reference"]]
    assert idm["policy"].tolist() == [IDM_REFERENCE]
    suite = SelectionConfig(episodes=3, variants=1, replays_per_direction=1)
    assert idm["ar1_mean_study_reward"].iloc[0] == pytest.approx(idm_ar1_reward(suite))
    ranked = ranked[~ranked["reference"]].drop(columns="reference")
    assert sorted(ranked["policy"]) == sorted([str(policy), str(copy)])
    assert ranked["follows"].dtype == bool
    # the same weights give the same figures on the same suite
    figures = ranked.drop(columns="policy")
    pd.testing.assert_series_equal(figures.iloc[0], figures.iloc[1], check_names=False)
    metrics = pd.read_parquet(out / "suite_metrics.parquet")
    assert set(metrics["scenario"]) == {
        "ar1",
        "sine",
        "rhine",
        "platoon",
        "sine_variants",
        "rhine_variants",
        "platoon_variants",
        "replay",
    }
    # the events file's upstream and downstream pairs
    replays = metrics[metrics["scenario"] == "replay"]
    assert set(replays["replay_event"]) == {1, 2}
    assert replays["min_speed_ms"].notna().all()
    # episodes, cases, one variant per scenario, two replays
    assert ranked["runs"].iloc[0] == 3 + 3 + 3 + 2
    # a folder without a policy is named
    result = CliRunner().invoke(app, ["select", str(tmp_path), "--out", str(out), "--quiet"])
    assert result.exit_code != 0
    assert "no policy.json" in result.output
    assert str(tmp_path) in result.output
    # the report seed is refused
    bad = CliRunner().invoke(app, [*args, "--seed", "2000000", "--out", str(out), "--quiet"])
    assert bad.exit_code != 0
    assert "report seed" in bad.output
    # ranking by the pass chance needs one set of episodes: refused before any run
    few = CliRunner().invoke(app, [*args, "--rank-by", "pass_chance", "--out", str(out), "-q"])
    assert few.exit_code == 2
    assert "needs at least 1500 AR(1) episodes" in few.output


@pytest.mark.parametrize(("flag", "increasing"), [([], True), (["--km-falls-downstream"], False)])
def test_select_passes_the_profiles_km_direction_on(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, flag: list[str], increasing: bool
) -> None:
    seen = {}

    def capture(policies, out, profile, *args, **kwargs) -> pd.DataFrame:
        seen["profile"] = profile
        return pd.DataFrame()

    monkeypatch.setattr(selection, "select_policies", capture)
    args = ["select", str(tmp_path), "--out", str(tmp_path / "out"), "--replays-per-direction"]
    result = CliRunner().invoke(app, [*args, "0", "-q", *flag])
    assert result.exit_code == 0, result.output
    assert seen["profile"].km_increases_downstream is increasing
