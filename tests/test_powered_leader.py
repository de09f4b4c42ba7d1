"""A leader that is a vessel: its engine power share an AR(1) process (issue 17).

The study's leader speed is an AR(1) process whose innovations (0.18 m/s per second) are
nine times the follower's full-power acceleration; validation's leaders are vessels driven by
engine power. The powered leader is the training world's option to cover them.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ais_follow.errors import ConfigError
from ais_follow.rl.config import load_train_config
from ais_follow.sim import dynamics
from ais_follow.sim.processes import AR1, ProcessConfig
from ais_follow.sim.simulator import (
    EnvConfig,
    draw_reset,
    draw_step,
    reset_batch,
    river_geometry,
    step_batch,
)

SHARE = AR1(0.45 * (1 - 0.995), 0.995, 0.2**2 * (1 - 0.995**2))
POWERED = EnvConfig(processes=ProcessConfig(leader_power_share=SHARE, min_depth_below_keel_m=0.3))


def test_the_studys_leader_has_no_engine() -> None:
    state = reset_batch(EnvConfig(), draw_reset(np.random.default_rng(0), 8))
    assert state.leader_power_w is None
    after, _ = step_batch(
        EnvConfig(), state, np.full(8, 0.5), draw_step(np.random.default_rng(1), 8)
    )
    assert after.leader_power_w is None


def test_a_powered_leader_starts_at_the_power_that_holds_its_speed() -> None:
    state = reset_batch(POWERED, draw_reset(np.random.default_rng(0), 500))
    low, high = POWERED.processes.leader_power_share_range
    p_max = POWERED.vessel.p_max_w
    assert (state.leader_power_w >= low * p_max).all()
    assert (state.leader_power_w <= high * p_max).all()
    at_low, at_high = state.leader_power_w == low * p_max, state.leader_power_w == high * p_max
    held = ~at_low & ~at_high
    assert held.mean() > 0.3
    accel = dynamics.acceleration(
        POWERED.vessel, state.leader_power_w, state.river.leader_speed_ms, river_geometry(state)
    )
    np.testing.assert_allclose(accel[held], 0.0, atol=1e-6)
    # where the range does not hold the speed, the leader starts to slow down or speed up
    assert (accel[at_high] < 0).all()
    assert (accel[at_low] >= 0).all()


def test_a_powered_leader_moves_by_the_vessel_dynamics_and_accelerates_as_a_vessel() -> None:
    rng = np.random.default_rng(2)
    n = 300
    state = reset_batch(POWERED, draw_reset(rng, n))
    speeds = [state.river.leader_speed_ms]
    for _ in range(1000):
        normals = draw_step(rng, n)
        after, _ = step_batch(POWERED, state, np.full(n, 0.4), normals)
        # the power share took one AR(1) step (clipped); the speed one step of the dynamics
        share = np.clip(
            SHARE.step(state.leader_power_w / POWERED.vessel.p_max_w, normals[0]), 0.05, 1
        )
        np.testing.assert_allclose(after.leader_power_w, share * POWERED.vessel.p_max_w)
        expected, _, _ = dynamics.step(
            POWERED.vessel,
            after.leader_power_w,
            state.river.leader_speed_ms,
            state.leader_position_m,
            river_geometry(state),
            POWERED.dt_s,
        )
        floor = after.river.stream_ms + POWERED.processes.min_leader_speed_through_water_ms
        np.testing.assert_allclose(after.river.leader_speed_ms, np.maximum(expected, floor))
        speeds.append(after.river.leader_speed_ms)
        state = after._replace(done=np.zeros(n, bool))
    change = np.diff(np.array(speeds), axis=0)
    study = np.sqrt(ProcessConfig().leader_speed.variance)  # 0.18 m/s per step
    assert np.median(np.abs(change)) < 0.1 * study
    assert np.percentile(np.abs(change), 99) < 0.5 * study


def test_the_powered_leader_loads_from_toml_and_is_checked(tmp_path: Path) -> None:
    path = tmp_path / "train.toml"
    path.write_text(
        "[env.processes.leader_power_share]\nc = 0.00225\nphi = 0.995\nvariance = 0.0004\n"
        "[env.processes]\nleader_power_share_range = [0.1, 0.9]\n"
    )
    processes = load_train_config(path).env.processes
    assert processes.leader_power_share == AR1(0.00225, 0.995, 0.0004)
    assert processes.leader_power_share_range == (0.1, 0.9)
    with pytest.raises(ConfigError, match="leader_power_share_range"):
        replace(processes, leader_power_share_range=(0.9, 0.1))
