"""Metrics on hand-made trajectories, the IDM baseline, scenarios and the validate report."""

from __future__ import annotations

import math
import tomllib
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from aisfollow_cli.main import app
from typer.testing import CliRunner

from ais_follow.errors import AisFollowWarning, ConfigError, InputError
from ais_follow.events.job import DEFAULT_PROFILE, run_extract
from ais_follow.reward.function import RewardConfig
from ais_follow.river.profile import RiverProfile, load_profile
from ais_follow.sim import dynamics
from ais_follow.sim.simulator import EnvConfig
from ais_follow.validation.config import VariantConfig
from ais_follow.validation.controllers import (
    FollowerState,
    IDMController,
    IDMParams,
    idm_acceleration,
)
from ais_follow.validation.job import (
    river_markdown,
    run_ar1,
    traced_ar1_episodes,
    unavoidable_ar1_episodes,
    validate,
)
from ais_follow.validation.metrics import (
    central_interval,
    follower_metrics,
    min_under_keel_clearance_m,
    string_stability,
)
from ais_follow.validation.scenarios import (
    ProfileRiver,
    SineRiver,
    load_recorded_pair,
    load_recorded_pairs,
    platoon_case,
    replay_scenario,
    rhine_case,
    smooth_steps,
    validation_world,
)
from ais_follow.validation.variants import _start_km

CONFIG = EnvConfig()
KEPT_GUARDED = "mix_closing_rate_m200_s15_b8_guard_coast_half"
"""A shipped policy with a power-rate bound (8 kW/s up, 12 kW/s down)."""


def test_string_stability_ratio_of_known_trajectories() -> None:
    t = np.arange(0, 2000.0)
    wave = np.sin(2 * np.pi * t / 300.0)
    leader = 4.0 + 0.4 * wave
    damped = 4.0 + 0.2 * wave  # half the amplitude
    amplified = 4.0 + 0.3 * wave  # 1.5 times follower 1
    result = string_stability(
        [leader, damped, amplified], t, transient_s=500.0, window_s=(600.0, 1500.0)
    )
    np.testing.assert_allclose(result["std_ratio"], [0.5, 1.5], rtol=1e-3)
    np.testing.assert_allclose(result["ptp_ratio"], [0.5, 1.5], rtol=1e-3)
    assert result["string_stable"] is False
    stable = string_stability([leader, damped, damped * 0 + 4.0 + 0.1 * wave], t, transient_s=500.0)
    assert stable["string_stable"] is True


def test_the_summary_names_the_ratio_and_follower_that_break_string_stability() -> None:
    from ais_follow.validation.job import _string_lines

    block = pd.DataFrame(
        {
            "controller": ["rl"] * 3 + ["idm"] * 3,
            "follower": [1, 2, 3] * 2,
            "string_stability_ratio": [0.92, 0.90, 0.87, 0.8, 0.9, 0.95],
            "string_stability_ptp_ratio": [0.97, 1.031, 1.01, 0.9, 0.7, 0.8],
        }
    )
    block["string_stable"] = (
        (block["string_stability_ratio"] <= 1) & (block["string_stability_ptp_ratio"] <= 1)
    ).astype(int)
    rl, idm = _string_lines(block)
    assert "not string stable" in rl
    assert "largest std ratio 0.920 at follower 1" in rl
    assert "largest peak-to-peak ratio 1.031 at follower 2" in rl
    assert idm == "- idm: string stable (every ratio at or below 1)."


def test_follower_metrics_on_a_hand_made_run() -> None:
    dt = 1.0
    t = np.arange(0, 11.0)
    speed = 3.0 + 0.1 * t  # 0.1 m/s^2 throughout: no jerk
    speed[-1] = speed[-2] - 0.3  # then a 0.3 m/s^2 deceleration
    power = np.r_[np.zeros(5), np.full(6, 2e5)]  # one jump of 200 kW in one second
    gap = np.linspace(300.0, -5.0, 11)  # ends in a collision
    time_gap = gap / 3.0
    reward = np.full(11, 0.002)
    collided = gap <= 0
    no = np.zeros(11, bool)
    m = follower_metrics(gap, time_gap, speed, power, reward, collided, no, dt, 5.41, 1.06)
    assert m.collided
    assert not m.grounded
    assert m.min_gap_m == -5.0
    assert m.max_accel_ms2 == pytest.approx(0.1)
    assert m.max_decel_ms2 == pytest.approx(0.3)
    assert m.rms_jerk_ms3 == pytest.approx(math.sqrt(0.4**2 / 9))  # one jerk of -0.4 in 9
    assert m.max_power_rate_w_s == 2e5
    assert m.rms_power_rate_w_s == pytest.approx(2e5 / math.sqrt(10))
    assert m.mean_reward == pytest.approx(0.002)
    assert m.min_speed_ms == pytest.approx(3.0)
    drifting = speed - 3.5  # backwards with the stream for the first five seconds
    assert follower_metrics(
        gap, time_gap, drifting, power, reward, collided, no, dt, 5.41, 1.06
    ).min_speed_ms == pytest.approx(-0.5)
    # a series that starts at the study's P_0 = 0: the first step's change is left out
    started = np.r_[0.0, np.full(10, 6e5)]
    args = (gap, time_gap, speed, started, reward, collided, no, dt, 5.41, 1.06)
    assert follower_metrics(*args).max_power_rate_w_s == 6e5
    assert follower_metrics(*args, starts_at_initial_power=True).max_power_rate_w_s == 0.0
    low, high = central_interval(5.41, 1.06)
    assert low == pytest.approx(math.exp(5.41 - 1.2816 * 1.06), rel=1e-3)
    inside = ((time_gap >= low) & (time_gap <= high)).mean()
    assert m.share_time_gap_in_central_80 == pytest.approx(inside)


def test_idm_free_road_and_closing_in() -> None:
    params = IDMParams()
    one = np.ones(1)
    free = FollowerState(one * 2.0, one * 0, one * 1e6, one * 2.0, one * 5.0, one * 1600, one * 0)
    assert idm_acceleration(params, free)[0] == pytest.approx(
        params.max_accel_ms2 * (1 - (2.0 / 4.5) ** 4), rel=1e-3
    )
    close = FollowerState(
        one * 4.0, one * 0, one * 150.0, one * 3.0, one * 5.0, one * 1600, one * 0
    )
    assert idm_acceleration(params, close)[0] < -params.comfortable_decel_ms2


def test_idm_power_by_inverse_dynamics() -> None:
    vessel = CONFIG.vessel
    controller = IDMController(vessel, IDMParams())
    one = np.ones(1)
    state = FollowerState(
        one * 3.0, one * 0, one * 2000.0, one * 3.0, one * 5.3, one * 1664.0, one * 0.0
    )
    power = controller(state)
    accel = dynamics.acceleration(
        vessel, power, state.speed_ms, dynamics.RiverGeometry(one * 5.3, one * 1664.0, one * 0.0)
    )
    assert accel[0] == pytest.approx(idm_acceleration(controller.params, state)[0], rel=1e-6)
    assert 0 <= power[0] <= vessel.p_max_w


def test_smooth_steps_and_sine_river() -> None:
    f = smooth_steps([(0, 2.0), (100, 3.0)], ramp_s=50.0)
    assert (f(0), f(100), f(125), f(150), f(1000)) == (2.0, 2.0, 2.5, 3.0, 3.0)
    depth, _, _ = SineRiver().at(np.array([0.0, 2000.0]), np.zeros(2))
    assert depth[0] == pytest.approx(4.0)
    assert depth[1] == pytest.approx(5.5)


def test_under_keel_clearance_is_the_depth_less_the_barrass_squat() -> None:
    vessel = CONFIG.vessel
    depth = np.array([3.0, 0.4, 1.0, 2.0])
    area = np.array([900.0, 700.0, 1_200.0, 500.0])
    at_rest = np.zeros(4)
    assert min_under_keel_clearance_m(vessel, depth, at_rest, area) == pytest.approx(0.4)
    speed = np.array([2.0, 5.0, 4.0, 3.0])
    # Barrass by hand: C_B (A_M / A)^0.81 (1.94 v)^2.08 / 20, A_M the midship section
    midship = vessel.midship_area_m2  # the rivers are wide enough for A itself to count
    by_hand = vessel.block_coefficient * (midship / area) ** 0.81 * (1.94 * speed) ** 2.08 / 20
    least = min_under_keel_clearance_m(vessel, depth, speed, area)
    assert least == pytest.approx(float(np.min(depth - by_hand)), rel=1e-9)
    assert by_hand[1] > 0.4  # 5 m/s in 700 m^2 over 0.4 m: grounded, so the margin is negative
    assert least == pytest.approx(0.4 - by_hand[1], rel=1e-9)
    assert least < 0


def test_traced_ar1_episodes_are_the_first_and_the_worst() -> None:
    rows = [
        {"episode": e, "collided": 0, "grounded": 0, "min_gap_m": 300.0}
        | {"min_under_keel_clearance_m": 1.0}
        for e in range(8)
    ]
    rows[2]["collided"] = 1
    rows[3]["grounded"] = 1
    rows[5]["min_gap_m"] = 120.0  # the least gap of the safe ones
    rows[2]["min_gap_m"] = -1.0
    rows[6]["min_under_keel_clearance_m"] = -0.1
    rows[7]["min_under_keel_clearance_m"] = 0.05
    assert traced_ar1_episodes(rows) == [0, 2, 3, 6]
    rows[2]["min_gap_m"] = 400.0
    rows[6]["min_under_keel_clearance_m"] = 0.5
    assert traced_ar1_episodes(rows) == [0, 2, 3, 5, 7]


class _FullPower:
    """Every follower at full power, the other extreme from zero power."""

    name = "full_power"

    def __call__(self, state: FollowerState) -> np.ndarray:
        return np.full(np.shape(state.speed_ms), CONFIG.vessel.p_max_w)


def test_an_ar1_episode_failed_at_zero_power_is_failed_by_every_controller(tmp_path: Path) -> None:
    world = validation_world(RewardConfig())
    shallow = replace(  # the depth may reach 0 m: groundings at any speed through the water
        world,
        episode_steps=200,
        processes=replace(world.processes, min_depth_below_keel_m=0.0),
    )
    flags = unavoidable_ar1_episodes(shallow, 60, 3)
    assert 0 < flags.sum() < 60
    idm = IDMController(CONFIG.vessel, IDMParams())
    failed = {}
    for controller in (idm, _FullPower()):
        frame = run_ar1(shallow, controller, 60, 3)
        episode_failed = (frame["grounded"] | frame["collided"]).groupby(frame["episode"]).any()
        failed[controller.name] = episode_failed.to_numpy()
        assert failed[controller.name][flags].all()  # every unavoidable episode fails
    assert failed["full_power"].sum() > flags.sum()  # and full power fails others too
    metrics = validate(
        [idm], tmp_path, config=shallow, profile=load_profile(DEFAULT_PROFILE),
        scenarios=("ar1",), episodes=60, seed=3,
    )  # fmt: skip
    row = metrics.iloc[0]
    assert row["unavoidable"] == flags.sum()
    episodes = pd.read_csv(tmp_path / "ar1_episodes.csv")
    assert (episodes["unavoidable"].to_numpy() == flags).all()
    assert row["grounded_avoidable"] == episodes.loc[~flags, "grounded"].sum()
    assert row["grounded_avoidable"] + row["collided_avoidable"] == (failed["idm"] & ~flags).sum()
    summary = (tmp_path / "summary.md").read_text()
    assert f"{int(flags.sum())} episodes unavoidable (grounded or collided even at zero" in summary


def test_validate_writes_the_report(tmp_path: Path) -> None:
    idm = IDMController(CONFIG.vessel, IDMParams())
    metrics = validate(
        [idm],
        tmp_path,
        config=CONFIG,
        profile=load_profile(DEFAULT_PROFILE),
        scenarios=("ar1", "platoon"),
        episodes=20,
    )
    assert set(metrics["scenario"]) == {"ar1", "platoon"}
    assert len(metrics[metrics["scenario"] == "platoon"]) == 5
    for name in (
        "metrics.csv",
        "metrics.parquet",
        "summary.md",
        "ar1.png",
        "platoon.png",
        "timeseries/platoon_idm.parquet",
    ):
        assert (tmp_path / name).exists(), name
    saved = pd.read_parquet(tmp_path / "metrics.parquet")
    for column in (
        "scenario",
        "controller",
        "follower",
        "collided",
        "min_gap_m",
        "min_time_gap_s",
        "mean_time_gap_s",
        "rms_power_rate_w_s",
        "max_decel_ms2",
        "string_stability_ratio",
    ):
        assert column in saved, column
    platoon = saved[saved["scenario"] == "platoon"]
    assert platoon["collided"].sum() == 0
    assert platoon["string_stability_ratio"].notna().all()
    # every AR(1) episode behind the mean row: its minima and means are the episodes'
    episodes = pd.read_parquet(tmp_path / "ar1_episodes.parquet")
    assert sorted(episodes["episode"]) == list(range(20))
    assert len(pd.read_csv(tmp_path / "ar1_episodes.csv")) == 20
    ar1 = saved[saved["scenario"] == "ar1"].iloc[0]
    assert ar1["min_gap_m"] == pytest.approx(episodes["min_gap_m"].min())
    assert ar1["rms_power_rate_w_s"] == pytest.approx(episodes["rms_power_rate_w_s"].mean())
    assert ar1["collided"] == episodes["collided"].sum()
    least = episodes["min_under_keel_clearance_m"]
    assert ar1["min_under_keel_clearance_m"] == pytest.approx(least.min())
    assert ((least < 0) == (episodes["grounded"] > 0)).all()  # the grounding test's margin
    # the AR(1) time series keeps episode 0 and the worst, each with its clearance per step
    traced = pd.read_parquet(tmp_path / "timeseries" / "ar1_idm.parquet")
    by_episode = episodes.set_index("episode")
    kept = sorted(traced["episode"].unique())
    assert kept == traced_ar1_episodes(episodes.to_dict("records"))
    worst_gap = int(episodes.loc[episodes["min_gap_m"].idxmin(), "episode"])
    worst_clearance = int(episodes.loc[least.idxmin(), "episode"])
    assert {0, worst_gap, worst_clearance} <= set(kept)
    assert len(kept) < 20
    per_step = traced.groupby("episode")["under_keel_clearance_m"].min()
    assert per_step.to_numpy() == pytest.approx(
        by_episode.loc[kept, "min_under_keel_clearance_m"].to_numpy()
    )
    summary = (tmp_path / "summary.md").read_text()
    assert "## platoon" in summary
    assert "string stable" in summary


def test_cli_validate_without_a_policy_is_a_clear_error(tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(
        app, ["validate", "--out", str(tmp_path / "r"), "--policy", str(tmp_path / "none")]
    )
    assert result.exit_code == 2
    assert "no policy.json" in result.output


def test_the_bounded_idm_moves_its_power_no_faster_than_the_bound() -> None:
    bounded = IDMController(
        CONFIG.vessel,
        IDMParams(),
        power_rate_limit_w_s=8000.0,
        power_cut_rate_limit_w_s=12000.0,
        dt_s=2.0,
    )
    free = IDMController(CONFIG.vessel, IDMParams())
    # slow and far behind (the IDM asks for full power); fast and close (it asks for 0 W)
    state = FollowerState(
        speed_ms=np.array([2.0, 5.0]),
        power_w=np.array([0.0, 8e5]),
        gap_m=np.array([5000.0, 30.0]),
        leader_speed_ms=np.array([4.0, 2.0]),
        depth_below_keel_m=np.full(2, 4.0),
        cross_section_m2=np.full(2, 1500.0),
        stream_ms=np.zeros(2),
    )
    asked = free(state)
    assert asked[0] > 16000.0  # far more than the bound allows in a step
    assert asked[1] < 8e5 - 24000.0
    np.testing.assert_allclose(bounded(state), [16000.0, 8e5 - 24000.0])
    within = replace(state, power_w=asked + np.array([-1000.0, 1000.0]))
    np.testing.assert_allclose(bounded(within), free(within))  # within reach: the IDM's own
    with pytest.raises(ConfigError, match="power_cut_rate_limit_w_s needs"):
        IDMController(CONFIG.vessel, IDMParams(), power_cut_rate_limit_w_s=1.0)


def test_cli_validate_runs_the_idm_under_the_policys_bound(tmp_path: Path) -> None:
    runner = CliRunner()
    kept = Path(__file__).resolve().parents[1] / "models" / KEPT_GUARDED
    command = ["validate", "--scenarios", "ar1", "--episodes", "5", "--quiet"]
    result = runner.invoke(
        app,
        [*command, "--controllers", "idm,idm_bounded", "--policy", str(kept), "--out",
         str(tmp_path / "r")],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    rates = pd.read_csv(tmp_path / "r" / "ar1_episodes.csv").groupby("controller")
    largest = rates["max_power_rate_w_s"].max()
    assert largest["idm_bounded"] <= 12000.0 + 1e-6  # the kept policy's cut bound
    assert largest["idm"] > 5 * largest["idm_bounded"]
    unbounded = Path(__file__).resolve().parents[1] / "models" / "ddpg_paper"
    result = runner.invoke(
        app,
        [*command, "--controllers", "idm_bounded", "--policy", str(unbounded), "--out",
         str(tmp_path / "u")],
    )  # fmt: skip
    assert result.exit_code != 0
    assert "idm_bounded takes the policy's power-rate bound" in result.output


def test_cli_validate_runs_the_policys_guard_alone_beside_it(tmp_path: Path) -> None:
    runner = CliRunner()
    kept = Path(__file__).resolve().parents[1] / "models" / KEPT_GUARDED
    command = ["validate", "--scenarios", "ar1,sine", "--episodes", "8", "--quiet"]
    result = runner.invoke(
        app,
        [*command, "--controllers", "rl,guard", "--policy", str(kept), "--out",
         str(tmp_path / "r")],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    metrics = pd.read_csv(tmp_path / "r" / "metrics.csv").set_index(["scenario", "controller"])
    assert {"rl", "guard"} <= set(metrics.index.get_level_values("controller"))
    sine = pd.read_parquet(tmp_path / "r" / "timeseries" / "sine_guard.parquet")
    asked = sine.loc[sine["vessel"] == 1, "asked_power_w"].dropna()
    assert (asked == 1e6).all()  # the guard alone: full power asked at every step
    assert 0.0 < metrics.loc[("sine", "guard"), "guard_bound_share"] <= 1.0
    assert "guard" in (tmp_path / "r" / "summary.md").read_text()
    unguarded = Path(__file__).resolve().parents[1] / "models" / "ddpg_paper"
    result = runner.invoke(
        app,
        [*command, "--controllers", "guard", "--policy", str(unguarded), "--out",
         str(tmp_path / "u")],
    )  # fmt: skip
    assert result.exit_code != 0
    assert "coast guard alone, and this policy has none" in result.output


def _events(duration_s: float = 1200.0, event_id: int = 7) -> pd.DataFrame:
    """A hand-made events file: leader at 4.6 m/s, follower 0.1 m/s slower, gap from 200 m."""
    t = np.arange(0.0, duration_s + 1, 10.0)
    gap = 200.0 + 0.1 * t
    return pd.DataFrame(
        {
            "event_id": event_id,
            "time": pd.Timestamp("2024-05-01T08:00:00Z") + pd.to_timedelta(t, unit="s"),
            "follower_id": "F",
            "leader_id": "L",
            "direction": "downstream",
            "km": 540.0 + (4.5 * t) / 1000.0,
            "offset_m": 20.0,
            "gap_m": gap,
            "time_gap_s": gap / 3.0,
            "follower_speed_ms": 4.5,
            "leader_speed_ms": 4.6,
        }
    )


def test_recorded_pair_puts_the_leader_on_a_one_second_grid(tmp_path: Path) -> None:
    short = _events(300.0, event_id=1)
    path = tmp_path / "events.parquet"
    pd.concat([short, _events()], ignore_index=True).to_parquet(path)
    pair = load_recorded_pair(path)
    assert pair.event_id == 7  # the longest
    assert pair.direction == 1
    assert pair.time_s[-1] == 1200.0
    assert np.diff(pair.time_s).max() == 1.0
    np.testing.assert_allclose(pair.leader_stern_m, 200.0 + 4.6 * pair.time_s)
    # leader stern minus the recorded gap is the recorded follower's bow: 4.5 m/s from 0
    np.testing.assert_allclose(pair.leader_stern_m - pair.follower_gap_m, 4.5 * pair.time_s)
    with pytest.raises(InputError, match="no event 99"):
        load_recorded_pair(path, event_id=99)
    with pytest.raises(InputError, match="less than"):
        load_recorded_pair(path, event_id=1)
    pd.DataFrame({"time": [1]}).to_parquet(tmp_path / "bad.parquet")
    with pytest.raises(InputError, match=r"bad\.parquet"):
        load_recorded_pair(tmp_path / "bad.parquet")


def test_the_default_replay_event_has_no_bridged_dropout(tmp_path: Path) -> None:
    """A longer event with a 200 s dropout (bridged by extract) is passed over by default."""
    bridged = _events(2400.0, event_id=3)
    seconds = (bridged["time"] - bridged["time"].iloc[0]).dt.total_seconds()
    bridged = bridged[(seconds < 1000.0) | (seconds > 1200.0)]
    path = tmp_path / "events.parquet"
    pd.concat([bridged, _events(900.0, event_id=7)], ignore_index=True).to_parquet(path)
    assert load_recorded_pair(path).event_id == 7
    assert load_recorded_pair(path, event_id=3).time_s[-1] == 2400.0  # still when asked
    bridged.to_parquet(path)  # the only event: replayed, dropout and all
    assert load_recorded_pair(path).event_id == 3


def test_recorded_pairs_are_the_longest_of_each_direction_without_dropouts(
    tmp_path: Path,
) -> None:
    up = [_events(d, event_id=e).assign(direction="upstream") for d, e in ((900, 1), (1500, 2))]
    down = [_events(d, event_id=e) for d, e in ((1200, 3), (700, 4), (300, 5))]
    bridged = _events(3000.0, event_id=6).assign(direction="upstream")
    seconds = (bridged["time"] - bridged["time"].iloc[0]).dt.total_seconds()
    bridged = bridged[(seconds < 1000.0) | (seconds > 1200.0)]  # a 200 s dropout
    path = tmp_path / "events.parquet"
    pd.concat([*up, *down, bridged], ignore_index=True).to_parquet(path)
    pairs = load_recorded_pairs(path, per_direction=2)
    # upstream longest first, then downstream; the bridged and the too short (300 s) left out
    assert [p.event_id for p in pairs] == [2, 1, 3, 4]
    assert [p.direction for p in pairs] == [-1, -1, 1, 1]
    assert [p.event_id for p in load_recorded_pairs(path, per_direction=1)] == [2, 3]
    assert load_recorded_pairs(path, per_direction=0) == []
    _events(300.0).to_parquet(path)
    with pytest.raises(InputError, match=r"events\.parquet.*no event lasts 600 s"):
        load_recorded_pairs(path, per_direction=1)


def test_replay_moves_the_leader_as_recorded(tmp_path: Path) -> None:
    path = tmp_path / "events.parquet"
    _events().to_parquet(path)
    pair = load_recorded_pair(path)
    idm = IDMController(CONFIG.vessel, IDMParams())
    frame = replay_scenario(CONFIG, idm, load_profile(DEFAULT_PROFILE), pair)
    leader = frame[frame["vessel"] == 0]
    follower = frame[frame["vessel"] == 1]
    np.testing.assert_allclose(leader["speed_ms"].to_numpy()[1:], 4.6)
    np.testing.assert_allclose(np.diff(leader["position_m"].to_numpy()), 4.6)
    assert follower["gap_m"].iloc[0] == pytest.approx(200.0)
    np.testing.assert_allclose(follower["recorded_gap_m"], 200.0 + 0.1 * follower["time_s"])
    # started at cruise power, the follower holds its speed at first instead of slowing
    assert follower["speed_ms"].iloc[:30].min() > 4.3
    assert follower["power_w"].iloc[0] > 10e3


def test_validate_replay_has_the_recorded_follower_beside_the_controllers(tmp_path: Path) -> None:
    path = tmp_path / "events.parquet"
    _events().to_parquet(path)
    idm = IDMController(CONFIG.vessel, IDMParams())
    metrics = validate(
        [idm],
        tmp_path / "report",
        config=CONFIG,
        profile=load_profile(DEFAULT_PROFILE),
        scenarios=("replay",),
        replay=load_recorded_pair(path),
    )
    assert list(metrics["controller"]) == ["idm", "recorded"]
    recorded = metrics[metrics["controller"] == "recorded"].iloc[0]
    assert recorded["min_gap_m"] == pytest.approx(200.0)
    assert recorded["mean_gap_m"] == pytest.approx(260.0)
    assert math.isnan(recorded["rms_power_rate_w_s"])
    idm_row = metrics[metrics["controller"] == "idm"].iloc[0]
    assert idm_row["rms_gap_vs_recorded_m"] > 0
    assert (tmp_path / "report" / "replay.png").exists()
    assert "recorded follower" in (tmp_path / "report" / "summary.md").read_text()
    with pytest.raises(ConfigError, match="recorded pair"):
        validate([idm], tmp_path / "r2", config=CONFIG, profile=None, scenarios=("replay",))


def test_shipped_sample_events_are_the_extraction_of_the_sample(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[1] / "sample_data" / "synthetic"
    fresh = run_extract([root / "ais.parquet"], tmp_path / "events.parquet")
    shipped = pd.read_parquet(root / "events.parquet")  # GeoParquet: plain columns + geometry
    pd.testing.assert_frame_equal(fresh.samples, shipped.drop(columns="geometry"))


def test_cli_validate_uses_the_shipped_policy_by_default(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        app, ["validate", "--scenarios", "replay", "--out", str(tmp_path / "r"), "--quiet"]
    )
    assert result.exit_code == 0, result.output
    metrics = pd.read_csv(tmp_path / "r" / "metrics.csv")
    assert list(metrics["controller"]) == ["rl", "idm", "recorded"]
    assert metrics["rms_speed_vs_recorded_ms"].notna().all()
    assert (tmp_path / "r" / "timeseries" / "replay_rl.parquet").exists()


def test_validation_world_does_not_move_with_the_policys_training_world(tmp_path: Path) -> None:
    """The same policy, its config.toml claiming another training world: the same figures."""
    import shutil

    import tomli_w

    from ais_follow.configs import read_toml
    from ais_follow.resources import SHIPPED_POLICY, bundled

    original = tmp_path / "shipped"
    shutil.copytree(bundled(SHIPPED_POLICY), original)
    easier = tmp_path / "easier"
    shutil.copytree(original, easier)
    record = read_toml(easier / "config.toml")
    record["env"]["episode_steps"] = 150
    record["env"]["initial_gap_m"] = 900.0
    record["env"]["dt_s"] = 2.0
    record["env"]["processes"] = {
        "min_depth_below_keel_m": 3.0,
        "stream": {"c": 0.0, "phi": 0.5, "variance": 0.0001},
    }
    record["env"]["vessel"] = {"p_max_w": 2.0e6}
    (easier / "config.toml").write_text(tomli_w.dumps(record))
    tables = {}
    for name, folder in (("shipped", original), ("easier", easier)):
        out = tmp_path / f"report_{name}"
        result = CliRunner().invoke(
            app,
            [
                *("validate", "--policy", str(folder), "--scenarios", "ar1,sine"),
                *("--controllers", "rl", "--episodes", "40", "--out", str(out), "--quiet"),
            ],
        )
        assert result.exit_code == 0, result.output
        tables[name] = pd.read_csv(out / "metrics.csv")
    pd.testing.assert_frame_equal(tables["shipped"], tables["easier"])
    ar1 = tables["shipped"].set_index("scenario").loc["ar1"]
    assert ar1["episodes"] == 40
    # the world is the study's with 500 s episodes: the time series runs to 500 s
    series = pd.read_parquet(tmp_path / "report_easier" / "timeseries" / "ar1_rl.parquet")
    assert series["time_s"].max() == 500.0


def test_the_study_cases_start_on_another_profile_at_its_upstream_end() -> None:
    bundled = load_profile(DEFAULT_PROFILE)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the Middle Rhine holds km 530 and 540: no warning
        assert rhine_case(bundled).river.km_start == 530.0
        assert platoon_case(bundled).river.km_start == 540.0
    km = np.arange(1900.0, 1931.0)
    depth = 3.0 + 2.0 * (km - 1900.0) / 30.0  # deepening downstream: where a case runs shows
    other = RiverProfile(
        km,
        None,
        {
            "depth_m": depth,
            "width_m": np.full(km.shape, 250.0),
            "area_m2": 250.0 * depth,
            "stream_ms": np.full(km.shape, 1.0),
        },
        "danube.csv",
    )
    for case_of, name in ((rhine_case, "rhine"), (platoon_case, "platoon")):
        with pytest.warns(
            AisFollowWarning, match=rf"{name}: the study's start, km 5[34]0, is outside"
        ):
            case = case_of(other)
        assert case.river.km_start == 1900.0
        keel_depth, _, _ = case.river.at(np.array([0.0, 10_000.0]), np.array([0.0, 0.0]))
        assert keel_depth[1] > keel_depth[0]  # it runs along the profile, not at its end values


def _mirrored(profile: RiverProfile) -> RiverProfile:
    """The same river with its kilometres falling downstream (km' = 1000 - km)."""
    values = {name: column[::-1].copy() for name, column in profile.values.items()}  # along km
    return RiverProfile(1000.0 - profile.km[::-1], profile.offset_m, values, "mirrored", False)


def test_a_profile_whose_km_fall_downstream_runs_the_same_river() -> None:
    rhine = load_profile(DEFAULT_PROFILE)
    mirrored = _mirrored(rhine)
    assert mirrored.upstream_end_km == 1000.0 - rhine.km[0]
    position, offset = np.linspace(0.0, 20_000.0, 41), np.full(41, 25.0)
    for direction in (1, -1):  # the river seen along either travel is the same river
        expected = ProfileRiver(rhine, 560.0, direction=direction).at(position, offset)
        got = ProfileRiver(mirrored, 440.0, direction=direction).at(position, offset)
        for got_field, expected_field in zip(got, expected, strict=True):
            np.testing.assert_allclose(got_field, expected_field, rtol=1e-9, atol=1e-9)
        # variants start in the first quarter seen along the travel, on either profile
        for seed in range(5):
            config = VariantConfig()
            km = _start_km(np.random.default_rng(seed), config, rhine, direction)
            km_mirrored = _start_km(np.random.default_rng(seed), config, mirrored, direction)
            assert km_mirrored == pytest.approx(1000.0 - km, abs=1e-9)
    # outside the study's km, a case starts at the upstream end: km 528 of the Rhine
    with pytest.warns(AisFollowWarning, match="upstream end, km 472"):
        case = rhine_case(mirrored)
    expected = ProfileRiver(rhine, 528.0).at(position, offset)
    for got_field, expected_field in zip(case.river.at(position, offset), expected, strict=True):
        np.testing.assert_allclose(got_field, expected_field, rtol=1e-9, atol=1e-9)
    # the Rhine itself runs as before: km grow downstream by default
    assert load_profile(DEFAULT_PROFILE).km_increases_downstream
    assert not load_profile(DEFAULT_PROFILE, km_increases_downstream=False).km_increases_downstream


def test_cli_validate_reads_a_profile_whose_km_fall_downstream(tmp_path: Path) -> None:
    mirrored = _mirrored(load_profile(DEFAULT_PROFILE))
    table = pd.DataFrame(
        {
            "km": np.repeat(mirrored.km, len(mirrored.offset_m)),
            "offset_m": np.tile(mirrored.offset_m, len(mirrored.km)),
            **{name: column.ravel() for name, column in mirrored.values.items()},
        }
    )
    table.to_csv(tmp_path / "danube.csv", index=False)
    args = ["validate", "--controllers", "idm", "--scenarios", "rhine", "-q"]
    args += ["--profile", str(tmp_path / "danube.csv"), "--out", str(tmp_path / "report")]
    with pytest.warns(AisFollowWarning, match="upstream end, km 472"):  # the Rhine's km 528
        result = CliRunner().invoke(app, [*args, "--km-falls-downstream"])
    assert result.exit_code == 0, result.output
    summary = (tmp_path / "report" / "summary.md").read_text()
    assert "rhine ran on the profile" in summary
    assert "km 408.5 to 472, the km fall downstream" in summary
    assert "- rhine: from km 472, downstream (the study's km 530 is not on it)." in summary
    # validate.toml records the river, so --config on it repeats the run on it
    recorded = tomllib.loads((tmp_path / "report" / "validate.toml").read_text())
    assert recorded["profile"] == str((tmp_path / "danube.csv").resolve())
    assert recorded["km_falls_downstream"] is True
    again = ["validate", "--config", str(tmp_path / "report" / "validate.toml"), "-q"]
    with pytest.warns(AisFollowWarning, match="upstream end, km 472"):
        result = CliRunner().invoke(app, [*again, "--out", str(tmp_path / "again")])
    assert result.exit_code == 0, result.output
    pd.testing.assert_frame_equal(
        pd.read_csv(tmp_path / "again" / "metrics.csv"),
        pd.read_csv(tmp_path / "report" / "metrics.csv"),
    )
    bundled = river_markdown(load_profile(DEFAULT_PROFILE), ["sine", "platoon"])
    assert "the km grow downstream" in bundled
    assert "- platoon: from km 540, downstream." in bundled
    assert river_markdown(load_profile(DEFAULT_PROFILE), ["ar1", "sine"]) == ""


def test_cli_validate_records_the_events_file_it_replays(tmp_path: Path) -> None:
    _events().to_parquet(tmp_path / "events.parquet")  # a hand-made pair: recorded gap 200 m
    args = ["validate", "--controllers", "idm", "--scenarios", "replay", "-q"]
    first = [*args, "--events", str(tmp_path / "events.parquet"), "--out", str(tmp_path / "a")]
    assert CliRunner().invoke(app, first).exit_code == 0
    recorded = tomllib.loads((tmp_path / "a" / "validate.toml").read_text())
    assert recorded["events"] == str((tmp_path / "events.parquet").resolve())
    again = [*args, "--config", str(tmp_path / "a" / "validate.toml"), "--out", str(tmp_path / "b")]
    assert CliRunner().invoke(app, again).exit_code == 0
    metrics = pd.read_csv(tmp_path / "b" / "metrics.csv")
    pd.testing.assert_frame_equal(metrics, pd.read_csv(tmp_path / "a" / "metrics.csv"))
    row = metrics[metrics["controller"] == "recorded"].iloc[0]
    assert row["min_gap_m"] == pytest.approx(200.0)  # the hand-made pair, not the bundled day
