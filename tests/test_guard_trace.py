"""What a guarded policy asked for, what its guard allowed, and the share of steps it bound."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from ais_follow.errors import ConfigError
from ais_follow.reward.function import RewardConfig
from ais_follow.rl.policy import NumpyActor
from ais_follow.sim.observation import FollowerState, ObservationSpec
from ais_follow.sim.simulator import EnvConfig, coast_guard_cap_w, rate_limited_power_w
from ais_follow.validation.controllers import (
    IDMController,
    IDMParams,
    RLController,
    SafetyFilter,
    guard_alone,
    guard_trace,
)
from ais_follow.validation.job import _metrics_rows, guard_bound_share, run_ar1
from ais_follow.validation.scenarios import run_cases, sine_case, validation_world
from tests.conftest import guarded_world

WORLD = validation_world(RewardConfig())
GUARDED = guarded_world(45.0)


def _constant_actor(env: EnvConfig, bias: float) -> RLController:
    """A controller whose actor asks for one share of ``P_max`` (``tanh(bias)``) everywhere."""
    spec = ObservationSpec.from_env(env)
    actor = NumpyActor(weights=(np.zeros((1, spec.size)),), biases=(np.array([bias]),))
    return RLController(replace(actor.with_environment(env), observation=spec))


def _state() -> FollowerState:
    """Four followers at 4 m/s behind 4 m/s leaders, at 0.3 MW, from 60 to 900 m back."""
    gap = np.array([60.0, 200.0, 300.0, 900.0])
    ones = np.ones_like(gap)
    return FollowerState(
        4.0 * ones, 3e5 * ones, gap, 4.0 * ones, 3.0 * ones, 1200.0 * ones, 0 * ones
    )


def _replayed_power_w(frame: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Each step's power and the power its trace gives from the step before's, W."""
    ordered = frame.sort_values(["episode", "time_s"] if "episode" in frame else "time_s")
    later = ordered.groupby("episode" if "episode" in frame else "vessel").cumcount() > 0
    previous = ordered["power_w"].shift(1)[later].to_numpy()
    asked = np.minimum(ordered["asked_power_w"], ordered["guard_cap_w"])[later].to_numpy()
    replayed = rate_limited_power_w(asked, previous, 8000.0, 1.0, 12000.0)
    return ordered["power_w"][later].to_numpy(), replayed


def test_the_rl_controller_keeps_what_its_actor_asked_for_and_its_guard_allowed() -> None:
    controller = _constant_actor(GUARDED, 10.0)  # full power asked
    state = _state()
    power = controller(state)
    trace = guard_trace(controller)
    assert trace is not None
    np.testing.assert_allclose(trace.asked_power_w, GUARDED.vessel.p_max_w)
    guard = controller.actor.coast_guard
    assert guard is not None
    np.testing.assert_allclose(trace.guard_cap_w, coast_guard_cap_w(guard, state))
    assert trace.guard_cap_w[0] == 0.0  # 60 m back: the guard allows nothing
    assert trace.guard_cap_w[-1] == GUARDED.vessel.p_max_w  # 900 m back: all of it
    expected = rate_limited_power_w(np.minimum(1e6, trace.guard_cap_w), 3e5, 8000.0, 1.0, 12000.0)
    np.testing.assert_allclose(power, expected)
    # without a guard the cap is infinite; a filter passes its controller's trace on
    plain = _constant_actor(WORLD, 10.0)
    plain(state)
    assert np.isinf(guard_trace(plain).guard_cap_w).all()
    filtered = SafetyFilter(controller, GUARDED.vessel)
    filtered(state)
    assert guard_trace(filtered) is guard_trace(controller)
    controller.reset()
    assert guard_trace(controller) is None
    assert guard_trace(IDMController(WORLD.vessel, IDMParams())) is None


def test_the_bound_share_counts_the_steps_whose_cap_is_below_the_power_asked_for() -> None:
    asked = np.array([np.nan, 1e6, 1e6, 5e5, 5e5])
    cap = np.array([np.nan, 2e5, np.inf, 5e5 - 0.5, 4e5])
    assert guard_bound_share(asked, cap) == pytest.approx(2 / 4)  # 0.5 W below is no bind
    assert math.isnan(guard_bound_share(np.full(3, np.nan), np.full(3, np.nan)))


def test_ar1_validation_records_the_trace_the_power_follows_and_the_share() -> None:
    config = replace(GUARDED, episode_steps=300)
    frame = run_ar1(config, _constant_actor(config, 10.0), 12, 5)
    assert np.isfinite(frame[["asked_power_w", "guard_cap_w"]].to_numpy()).all()
    power, replayed = _replayed_power_w(frame)
    np.testing.assert_allclose(power, replayed, atol=1e-6)
    rows = _metrics_rows("ar1", "rl", frame, config)
    for row in rows:
        run = frame[frame["episode"] == row["episode"]]
        bound = (run["guard_cap_w"] < run["asked_power_w"] - 1.0).mean()
        assert row["guard_bound_share"] == pytest.approx(bound)
    shares = np.array([row["guard_bound_share"] for row in rows])
    assert 0.0 < shares.mean() < 1.0  # full power asked: the guard binds where it is close
    # an actor that asks for nothing is never bound; the IDM keeps no trace
    idle = _metrics_rows("ar1", "rl", run_ar1(config, _constant_actor(config, -10.0), 4, 5), config)
    assert all(row["guard_bound_share"] == 0.0 for row in idle)
    idm = run_ar1(config, IDMController(config.vessel, IDMParams()), 4, 5)
    assert idm["asked_power_w"].isna().all()
    assert all(math.isnan(r["guard_bound_share"]) for r in _metrics_rows("ar1", "idm", idm, config))


def test_a_scenario_run_records_each_steps_trace_beside_the_power_it_gave() -> None:
    run = run_cases(GUARDED, sine_case(), _constant_actor(GUARDED, 10.0)).frame(0)
    follower, leader = run[run["vessel"] == 1], run[run["vessel"] == 0]
    assert leader["asked_power_w"].isna().all()
    assert np.isnan(follower["asked_power_w"].iloc[0])  # the start's power was not asked for
    assert np.isfinite(follower["guard_cap_w"].iloc[1:]).all()
    power, replayed = _replayed_power_w(follower)
    np.testing.assert_allclose(power, replayed, atol=1e-6)
    share = _metrics_rows("sine", "rl", run, GUARDED)[0]["guard_bound_share"]
    assert 0.0 < share < 1.0


def test_the_guard_alone_is_the_policy_asking_for_full_power_behind_its_guard() -> None:
    trained = _constant_actor(GUARDED, -0.3)  # asks for 35 % of P_max everywhere
    alone = guard_alone(trained.actor)
    assert alone.name == "guard"
    assert alone.actor.coast_guard == trained.actor.coast_guard
    assert alone.actor.power_rate_limit_w_s == trained.actor.power_rate_limit_w_s
    state = _state()
    power = alone(state)
    np.testing.assert_array_equal(guard_trace(alone).asked_power_w, GUARDED.vessel.p_max_w)
    np.testing.assert_allclose(power, _constant_actor(GUARDED, 10.0)(state), rtol=1e-7)
    assert (trained(state) <= power).all()
    with pytest.raises(ConfigError, match="coast guard alone, and this policy has none"):
        guard_alone(_constant_actor(WORLD, 10.0).actor)
