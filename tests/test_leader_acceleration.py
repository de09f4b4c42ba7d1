"""The leader's acceleration as an observation (issue 17), in training and in validation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ais_follow.errors import ConfigError
from ais_follow.reward.function import RewardConfig
from ais_follow.sim.observation import (
    LEADER_ACCELERATION,
    STUDY_OBSERVATIONS,
    FollowerState,
    ObservationSpec,
)
from ais_follow.sim.rollout import rollout
from ais_follow.sim.simulator import (
    EnvConfig,
    draw_reset,
    draw_step,
    follower_state,
    reset_batch,
    sensed_after_step,
    step_batch,
)
from ais_follow.validation.scenarios import (
    ChainCase,
    Leader,
    SineRiver,
    run_cases,
    smooth_steps,
    validation_world,
)

CONFIG = EnvConfig(leader_accel_observation=True, accel_scale_ms2=0.02)


def _state(n: int, leader_accel_ms2: np.ndarray | None) -> FollowerState:
    one = np.ones(n)
    return FollowerState(
        3 * one, 0 * one, 500 * one, 3 * one, 3 * one, 1500 * one, 0 * one, leader_accel_ms2
    )


def test_the_spec_observes_the_clipped_scaled_acceleration_last() -> None:
    spec = ObservationSpec.from_env(CONFIG)
    assert spec.names == (*STUDY_OBSERVATIONS, LEADER_ACCELERATION)
    obs = spec.build(_state(3, np.array([0.01, -0.5, 1.0])))
    np.testing.assert_allclose(obs[:, -1], [0.5, -5.0, 5.0])  # 0.02 m/s^2 scale, clip 5
    assert ObservationSpec.from_json(spec.to_json(), "policy.json") == spec
    with pytest.raises(ValueError, match="leader's acceleration"):
        spec.build(_state(3, None))
    # a policy without it ignores what is sensed
    plain = ObservationSpec.from_env(EnvConfig())
    assert plain.build(_state(3, np.ones(3))).shape == (3, 7)
    with pytest.raises(ConfigError, match="observation names"):
        replace(spec, names=(*STUDY_OBSERVATIONS, LEADER_ACCELERATION, "time_gap"))
    with pytest.raises(ConfigError, match="positive"):
        replace(spec, accel_scale_ms2=0.0)
    with pytest.raises(ConfigError, match="accel_scale_ms2"):
        EnvConfig(accel_scale_ms2=-1.0)


def test_the_step_senses_the_leaders_change_of_speed() -> None:
    rng = np.random.default_rng(0)
    state = reset_batch(CONFIG, draw_reset(rng, 50))
    np.testing.assert_array_equal(follower_state(state).leader_accel_ms2, 0.0)
    after, info = step_batch(CONFIG, state, np.full(50, 0.5), draw_step(rng, 50))
    expected = (after.river.leader_speed_ms - state.river.leader_speed_ms) / CONFIG.dt_s
    np.testing.assert_allclose(info["leader_accel_ms2"], expected)
    np.testing.assert_allclose(follower_state(after).leader_accel_ms2, expected)
    np.testing.assert_allclose(sensed_after_step(info).leader_accel_ms2, expected)
    assert np.abs(expected).max() > 0.05  # the study's leader jumps 0.18 m/s per step
    # not kept in the state where it is not observed (the study's state, its checkpoints)
    plain = reset_batch(EnvConfig(), draw_reset(np.random.default_rng(0), 5))
    assert plain.leader_accel_ms2 is None


def test_validation_rollouts_sense_it_where_the_world_does_not_keep_it() -> None:
    world = replace(validation_world(RewardConfig()), episode_steps=20)
    assert not world.leader_accel_observation
    seen: list[np.ndarray] = []

    def act(state: FollowerState) -> np.ndarray:
        seen.append(np.array(state.leader_accel_ms2))
        return np.full(state.speed_ms.shape, 0.3)

    steps = list(rollout(world, act, 4, seed=5))
    np.testing.assert_array_equal(seen[0], 0.0)
    for k in range(1, len(steps)):
        np.testing.assert_allclose(seen[k], steps[k - 1].info["leader_accel_ms2"])


def test_chain_followers_sense_the_vessel_ahead_speeding_up() -> None:
    seen: list[FollowerState] = []

    def controller(state: FollowerState) -> np.ndarray:
        seen.append(state)
        return np.full(state.speed_ms.shape, 4e5)

    leader = Leader(speed_through_water_ms=smooth_steps([(0, 2.0), (50, 3.0)], 40.0))
    case = ChainCase(SineRiver(), leader, 120.0, 400.0, 2.0, n_followers=2)
    run = run_cases(EnvConfig(), case, controller).frame(0)
    speeds = run.pivot(index="time_s", columns="vessel", values="speed_ms").to_numpy()
    ahead = np.diff(speeds[:, :2], axis=0)  # leader and follower 1: ahead of followers 1, 2
    sensed = np.array([s.leader_accel_ms2 for s in seen])  # (steps, 2)
    np.testing.assert_array_equal(sensed[0], 0.0)
    np.testing.assert_allclose(sensed[1:], ahead[: len(sensed) - 1] / EnvConfig().dt_s)
    assert sensed[:, 0].max() > 0.01  # the leader's speed step was seen
