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
from ais_follow.sim.processes import AR1, ProcessConfig, advance
from ais_follow.sim.simulator import (
    EnvConfig,
    draw_reset,
    draw_step,
    powered_leader_step,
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


MIXED = replace(POWERED, processes=replace(POWERED.processes, powered_leader_share=0.3))


def test_a_mix_draws_each_episodes_leader_kind_apart_from_its_initial_speed() -> None:
    n = 20_000
    draws = draw_reset(np.random.default_rng(4), n)
    state = reset_batch(MIXED, draws)
    powered = state.leader_powered
    assert powered.dtype == bool
    assert abs(powered.mean() - 0.3) < 0.015
    # each kind's leader starts from a uniform number of its own part, rescaled to [0, 1)
    rescaled = np.where(powered, draws.leader_uniform / 0.3, (draws.leader_uniform - 0.3) / 0.7)
    assert ((rescaled >= 0) & (rescaled < 1)).all()
    for kind in (powered, ~powered):
        assert abs(rescaled[kind].mean() - 0.5) < 0.02
    # and then starts as a leader of that kind alone would from the rescaled number
    rescaled_draws = draws._replace(leader_uniform=rescaled)
    alone = {
        "powered": reset_batch(POWERED, rescaled_draws),
        "study": reset_batch(replace(MIXED, processes=ProcessConfig()), rescaled_draws),
    }
    for name, kind in (("powered", powered), ("study", ~powered)):
        np.testing.assert_array_equal(
            state.river.leader_speed_ms[kind], alone[name].river.leader_speed_ms[kind]
        )
    np.testing.assert_array_equal(
        state.leader_power_w[powered], alone["powered"].leader_power_w[powered]
    )
    # without a mix, no kinds are kept
    assert reset_batch(POWERED, draws).leader_powered is None


def test_in_a_mix_each_leader_moves_by_its_own_kind() -> None:
    rng = np.random.default_rng(5)
    n = 400
    state = reset_batch(MIXED, draw_reset(rng, n))
    powered = state.leader_powered
    for _ in range(300):
        normals = draw_step(rng, n)
        after, _ = step_batch(MIXED, state, np.full(n, 0.4), normals)
        study = advance(MIXED.processes, state.river, normals).leader_speed_ms
        _, engine = powered_leader_step(MIXED, state, normals[0])
        floor = after.river.stream_ms + MIXED.processes.min_leader_speed_through_water_ms
        np.testing.assert_allclose(
            after.river.leader_speed_ms, np.where(powered, np.maximum(engine, floor), study)
        )
        np.testing.assert_array_equal(after.leader_powered, powered)
        state = after._replace(done=np.zeros(n, bool))


def test_a_mix_steps_the_same_on_both_backends() -> None:
    jax = pytest.importorskip("jax", reason="the JAX backend is an optional extra")
    from ais_follow.sim import jax_backend as jb

    rng = np.random.default_rng(6)
    n = 200
    draws = draw_reset(rng, n)
    numpy_state = reset_batch(MIXED, draws)
    jax_state = jb.reset(MIXED, jax.tree_util.tree_map(jax.numpy.asarray, draws))
    for _ in range(300):
        normals = draw_step(rng, n)
        action = rng.random(n)
        numpy_state, _ = step_batch(MIXED, numpy_state, action, normals)
        jax_state, _ = jb.step(MIXED, jax_state, jax.numpy.asarray(action), normals)
    np.testing.assert_array_equal(np.asarray(jax_state.leader_powered), numpy_state.leader_powered)
    np.testing.assert_allclose(
        np.asarray(jax_state.river.leader_speed_ms), numpy_state.river.leader_speed_ms, rtol=1e-9
    )
    np.testing.assert_allclose(np.asarray(jax_state.gap_m), numpy_state.gap_m, rtol=1e-8, atol=1e-6)


def test_the_mix_loads_from_toml_and_is_checked(tmp_path: Path) -> None:
    path = tmp_path / "train.toml"
    path.write_text(
        "[env.processes]\npowered_leader_share = 0.5\n"
        "[env.processes.leader_power_share]\nc = 0.00225\nphi = 0.995\nvariance = 0.0004\n"
    )
    processes = load_train_config(path).env.processes
    assert processes.powered_leader_share == 0.5
    assert processes.mixes_leaders
    with pytest.raises(ConfigError, match="powered_leader_share must be in"):
        replace(processes, powered_leader_share=1.5)
    with pytest.raises(ConfigError, match=r"needs \[env\.processes\.leader_power_share\]"):
        ProcessConfig(powered_leader_share=0.5)
