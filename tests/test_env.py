"""The gymnasium environment, the batched simulator and the AR(1) processes."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from ais_follow import ENV_ID
from ais_follow.errors import AisFollowWarning, ConfigError
from ais_follow.reward.function import RewardConfig
from ais_follow.sim.env import VesselFollowingEnv, load_env_config
from ais_follow.sim.processes import ADVANCE_DRAWS, AR1, ProcessConfig, advance, initial_state
from ais_follow.sim.simulator import EnvConfig, FollowerState, FollowingSimulator, observation


def test_env_passes_gymnasium_and_sb3_checks() -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # unbounded Box, [0, 1] actions: by design
        check_env(gym.make(ENV_ID).unwrapped)
        # gymnasium imports the module itself with the "module:id" form
        assert gym.make(f"ais_follow.sim.env:{ENV_ID}").spec.id == ENV_ID
        sb3_check_env(VesselFollowingEnv())


def test_observation_is_the_studys_state() -> None:
    env = VesselFollowingEnv()
    obs, _ = env.reset(seed=1)
    state = env.simulator.state
    assert obs.shape == (7,)
    assert obs.dtype == np.float32
    assert obs[1] == 0.0  # P_0 = 0
    assert obs[2] == pytest.approx(600.0 / 800.0)
    assert obs[0] == pytest.approx(state.speed_ms[0] / 6.0)
    assert obs[3] == pytest.approx(
        (state.speed_ms[0] - state.river.leader_speed_ms[0]) / 6.0, rel=1e-5
    )
    assert obs[5] == pytest.approx(state.river.cross_section_m2[0] / 1500.0, rel=1e-5)
    obs, reward, _, _, info = env.step(np.array([1.0], np.float32))
    assert obs[1] == 1.0
    assert info["power_w"] == 1e6
    assert reward == pytest.approx(info["safety"] - 0.0004 * info["comfort"])
    assert info["comfort"] == pytest.approx(1.0)  # 0 -> 1 MW in one 1 s step
    for key in (
        "gap_m",
        "time_gap_s",
        "speed_ms",
        "leader_speed_ms",
        "stream_ms",
        "depth_below_keel_m",
    ):
        assert key in info


def test_identical_seeds_give_identical_episodes() -> None:
    def episode(seed: int) -> list:
        env = VesselFollowingEnv()
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for k in range(100):
            obs, _, terminated, truncated, _ = env.step(np.array([0.3 + 0.4 * (k % 2)], np.float32))
            out.append(obs)
            if terminated or truncated:
                break
        return out

    a, b, c = episode(7), episode(7), episode(8)
    np.testing.assert_array_equal(np.array(a), np.array(b))
    assert not np.array_equal(np.array(a), np.array(c))


def test_truncation_after_500_steps_and_collision_termination() -> None:
    deep = ProcessConfig(depth_below_keel=AR1(0.25, 0.95, 0.0))  # 5 m below keel throughout
    env = VesselFollowingEnv(EnvConfig(processes=deep))
    env.reset(seed=3)
    steps = 0
    for _ in range(500):
        _, _, terminated, truncated, info = env.step(np.array([0.0], np.float32))
        steps += 1
        if terminated or truncated:
            break
    assert truncated  # idle: the leader pulls away, nothing ends the episode early
    assert steps == 500
    slow_leader = ProcessConfig(
        leader_speed=AR1(1.0, 0.5, 0.0),  # 2 m/s throughout
        depth_below_keel=AR1(0.25, 0.95, 0.0),
        stream=AR1(0.0, 0.5, 0.0),
    )
    env = VesselFollowingEnv(EnvConfig(processes=slow_leader, initial_gap_m=20.0))
    env.reset(seed=3)
    for _ in range(500):
        _, _, terminated, _, info = env.step(np.array([1.0], np.float32))
        if terminated:
            break
    assert info["collision"]
    assert info["gap_m"] <= 0


def test_grounding_terminates() -> None:
    processes = ProcessConfig(depth_below_keel=AR1(0.0, 0.0, 0.0))  # depth below keel stays 0
    env = VesselFollowingEnv(EnvConfig(processes=processes))
    env.reset(seed=0)
    _, _, terminated, _, info = env.step(np.array([1.0], np.float32))
    assert terminated
    assert info["grounding"]
    lenient = VesselFollowingEnv(EnvConfig(processes=processes, terminate_on_grounding=False))
    lenient.reset(seed=0)
    _, _, terminated, _, info = lenient.step(np.array([1.0], np.float32))
    assert info["grounding"]
    assert not terminated


def test_random_and_constant_policies_1000_episodes_without_nan() -> None:
    rng = np.random.default_rng(0)
    for policy in ("random", "constant"):
        sim = FollowingSimulator(n=1000)
        obs = sim.reset(rng)
        alive = np.ones(1000, bool)
        for _ in range(500):
            action = rng.random(1000) if policy == "random" else np.full(1000, 0.6)
            obs, info = sim.step(action, rng)
            assert np.isfinite(obs[alive]).all()
            assert np.isfinite(info["reward"][alive]).all()
            alive &= ~info["terminated"]
        assert alive.sum() > 0


def test_ar1_processes_match_their_stationary_moments_and_bounds() -> None:
    config = ProcessConfig()
    rng = np.random.default_rng(0)
    state = initial_state(config, rng.standard_normal((4, 20_000)))
    assert (state.depth_below_keel_m >= 0).all()
    assert (state.leader_speed_ms - state.stream_ms >= 2.0 - 1e-12).all()
    area = config.cross_section
    assert state.cross_section_m2.mean() == pytest.approx(area.c / (1 - area.phi), rel=0.01)
    assert state.cross_section_m2.std() == pytest.approx(
        np.sqrt(area.variance / (1 - area.phi**2)), rel=0.03
    )
    for _ in range(200):
        state = advance(config, state, rng.standard_normal((ADVANCE_DRAWS, 20_000)))
    stream = config.stream
    assert state.stream_ms.std() == pytest.approx(
        np.sqrt(stream.variance / (1 - stream.phi**2)), rel=0.05
    )
    assert (state.leader_speed_ms - state.stream_ms >= 2.0 - 1e-12).all()
    with pytest.raises(ConfigError):
        AR1(0.0, 1.0, 0.1)


def test_reward_and_env_config_files(tmp_path: Path) -> None:
    reward = tmp_path / "reward.toml"
    reward.write_text("[time_gap]\nmu = 4.9\nsigma = 0.8\n[reward]\nbeta = 0.001\n")
    # a reward.toml sets the time-gap law only; an old file's beta is ignored with a warning
    with pytest.warns(AisFollowWarning, match="ignored"):
        env = gym.make(ENV_ID, reward=reward).unwrapped
    assert (env.config.reward.mu, env.config.reward.sigma, env.config.reward.beta) == (
        4.9,
        0.8,
        RewardConfig().beta,
    )
    config = tmp_path / "env.toml"
    config.write_text(
        "[env]\ninitial_gap_m = 400.0\n[env.vessel]\np_max_w = 1.5e6\n"
        "[env.processes.stream]\nc = 0.0\nphi = 0.9\nvariance = 0.01\n"
    )
    loaded = load_env_config(config)
    assert loaded.initial_gap_m == 400.0
    assert loaded.vessel.p_max_w == 1.5e6
    assert loaded.processes.stream.phi == 0.9
    config.write_text("[env]\ninitial_gap = 400.0\n")
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['initial_gap'\]"):
        load_env_config(config)
    config.write_text("[env.vessel]\nmass_kg = 'heavy'\n")
    with pytest.raises(ConfigError, match="expected a finite number"):
        load_env_config(config)


def test_optional_time_gap_observation() -> None:
    config = EnvConfig(time_gap_observation=True, t_scale_s=300.0)
    state = FollowerState(
        speed_ms=np.array([3.0, 1.0, 3.0]),
        power_w=np.zeros(3),
        gap_m=np.array([600.0, 600.0, 6000.0]),
        leader_speed_ms=np.array([3.0, 1.0, 3.0]),
        depth_below_keel_m=np.ones(3),
        cross_section_m2=np.full(3, 1500.0),
        stream_ms=np.array([1.0, 1.5, 1.0]),
    )
    obs = observation(config, state)
    assert obs.shape == (3, 8)
    # 600 m at 2 m/s through the water: 300 s; not moving through the water; clipped
    np.testing.assert_allclose(obs[:, 7], [1.0, 5.0, 5.0])
    np.testing.assert_allclose(obs[:, :7], observation(EnvConfig(), state))
    env = VesselFollowingEnv(config)
    first, _ = env.reset(seed=0)
    assert env.observation_space.shape == (8,)
    assert first.shape == (8,)
    with pytest.raises(ConfigError, match="t_scale_s"):
        EnvConfig(t_scale_s=0.0)


def test_non_finite_actions_and_steps_after_the_end_are_refused() -> None:
    env = VesselFollowingEnv()
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.array([0.5], np.float32))
    env.reset(seed=1)  # (seeds 3 and 125 of 0..199 start aground and end at the first step)
    for bad in (np.array([np.nan]), np.array([np.inf]), np.array([0.1, 0.2])):
        with pytest.raises(ValueError, match="one finite engine power share"):
            env.step(bad)
    obs, *_ = env.step(np.array([0.5], np.float32))  # a refused action changed nothing
    assert np.isfinite(obs).all()
    truncated = terminated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(np.array([0.5], np.float32))
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step(np.array([0.5], np.float32))
    obs, _ = env.reset(seed=4)
    assert np.isfinite(env.step(np.array([0.5], np.float32))[0]).all()
