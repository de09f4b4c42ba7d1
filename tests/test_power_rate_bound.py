"""A bound on the engine's change of power (issue 17): in the step, in the policy, in validation.

That both backends step it alike is in tests/test_jax_backend.py (its 500-step episode).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ais_follow.errors import ConfigError
from ais_follow.rl.config import load_train_config
from ais_follow.rl.policy import NumpyActor, load_policy, save_policy
from ais_follow.sim.observation import FollowerState, ObservationSpec
from ais_follow.sim.simulator import (
    EnvConfig,
    draw_reset,
    draw_step,
    rate_limited_power_w,
    reset_batch,
    step_batch,
)
from ais_follow.validation.controllers import RLController

LIMIT_W_S = 8000.0
REPO = Path(__file__).resolve().parents[1]


def _full_power_actor(env: EnvConfig) -> NumpyActor:
    """An actor that asks for full power whatever it sees (bias 10 before the tanh)."""
    size = ObservationSpec.from_env(env).size
    return NumpyActor(weights=(np.zeros((1, size)),), biases=(np.array([10.0]),))


def test_the_bound_clips_the_change_and_none_keeps_the_power() -> None:
    asked = np.array([0.0, 5_000.0, 20_000.0, 100_000.0])
    previous = np.array([10_000.0, 10_000.0, 10_000.0, 95_000.0])
    bounded = rate_limited_power_w(asked, previous, LIMIT_W_S, 2.0)  # 16 kW per 2 s step
    np.testing.assert_array_equal(bounded, [0.0, 5_000.0, 20_000.0, 100_000.0])
    bounded = rate_limited_power_w(asked, previous, LIMIT_W_S, 1.0)
    np.testing.assert_array_equal(bounded, [2_000.0, 5_000.0, 18_000.0, 100_000.0])
    assert rate_limited_power_w(asked, previous, 0.0, 1.0) is asked
    # a faster cut: down by at most 20 kW/s, up by at most 8 kW/s
    bounded = rate_limited_power_w(asked, previous, LIMIT_W_S, 1.0, cut_limit_w_s=20_000.0)
    np.testing.assert_array_equal(bounded, [0.0, 5_000.0, 18_000.0, 100_000.0])
    bounded = rate_limited_power_w(asked, previous, LIMIT_W_S, 0.25, cut_limit_w_s=20_000.0)
    np.testing.assert_array_equal(bounded, [5_000.0, 5_000.0, 12_000.0, 97_000.0])


def test_the_step_keeps_every_change_within_the_bound() -> None:
    rng = np.random.default_rng(4)
    for limit, cut in ((0.0, 0.0), (LIMIT_W_S, 0.0), (LIMIT_W_S, 2 * LIMIT_W_S)):
        config = EnvConfig(power_rate_limit_w_s=limit, power_cut_rate_limit_w_s=cut)
        state = reset_batch(config, draw_reset(rng, 64))
        rates = []
        for _ in range(200):  # random power shares: a chattering controller
            state, info = step_batch(config, state, rng.random(64), draw_step(rng, 64))
            rates.append(info["power_rate_w_s"])
            # the power the step reports is the one it applied
            np.testing.assert_allclose(state.power_w, info["power_w"])
        rates = np.concatenate(rates)
        if limit:  # it binds, and never more, each way
            assert rates.max() == pytest.approx(LIMIT_W_S)
            assert -rates.min() == pytest.approx(cut or LIMIT_W_S)
        else:
            assert np.abs(rates).max() > 10 * LIMIT_W_S


def test_the_config_rejects_a_bad_bound_and_reads_it_from_toml(tmp_path: Path) -> None:
    for bad in (-1.0, float("inf"), float("nan")):
        with pytest.raises(ConfigError, match="power_rate_limit_w_s"):
            EnvConfig(power_rate_limit_w_s=bad)
        with pytest.raises(ConfigError, match="power_cut_rate_limit_w_s"):
            EnvConfig(power_rate_limit_w_s=LIMIT_W_S, power_cut_rate_limit_w_s=bad)
    with pytest.raises(ConfigError, match="needs power_rate_limit_w_s"):
        EnvConfig(power_cut_rate_limit_w_s=LIMIT_W_S)  # a cut bound without a rise bound
    path = tmp_path / "train.toml"
    path.write_text("[env]\npower_rate_limit_w_s = 8000.0\npower_cut_rate_limit_w_s = 16000.0\n")
    env = load_train_config(path).env
    assert (env.power_rate_limit_w_s, env.power_cut_rate_limit_w_s) == (LIMIT_W_S, 16_000.0)


def test_a_policy_keeps_its_bound_and_applies_it_in_validation(tmp_path: Path) -> None:
    env = EnvConfig(power_rate_limit_w_s=LIMIT_W_S, dt_s=1.0)
    actor = _full_power_actor(env).with_environment(env)
    save_policy(tmp_path, actor, ObservationSpec.from_env(env), {})
    action = json.loads((tmp_path / "policy.json").read_text())["action"]
    assert action["power_rate_limit_w_s"] == LIMIT_W_S
    assert action["dt_s"] == 1.0
    loaded = load_policy(tmp_path)
    assert (loaded.power_rate_limit_w_s, loaded.control_dt_s) == (LIMIT_W_S, 1.0)
    one = np.ones(3)
    state = FollowerState(
        3 * one, np.array([0.0, 5e5, 1e6]), 500 * one, 3 * one, 3 * one, 1500 * one, 0 * one
    )
    # full power asked; the bounded policy moves 8 kW a step towards it
    np.testing.assert_allclose(RLController(loaded)(state), [8_000.0, 508_000.0, 1e6])
    unbounded = replace(loaded, power_rate_limit_w_s=0.0)
    np.testing.assert_allclose(RLController(unbounded)(state), 1e6)
    with pytest.raises(ConfigError, match="power_rate_limit_w_s"):
        replace(loaded, power_rate_limit_w_s=-5.0)


def test_a_policy_keeps_a_faster_cut_and_applies_it_in_validation(tmp_path: Path) -> None:
    env = EnvConfig(power_rate_limit_w_s=LIMIT_W_S, power_cut_rate_limit_w_s=20_000.0)
    size = ObservationSpec.from_env(env).size
    zero_power = NumpyActor(weights=(np.zeros((1, size)),), biases=(np.array([-10.0]),))
    save_policy(tmp_path, zero_power.with_environment(env), ObservationSpec.from_env(env), {})
    action = json.loads((tmp_path / "policy.json").read_text())["action"]
    assert action["power_cut_rate_limit_w_s"] == 20_000.0
    loaded = load_policy(tmp_path)
    assert (loaded.power_rate_limit_w_s, loaded.power_cut_rate_limit_w_s) == (LIMIT_W_S, 2e4)
    one = np.ones(2)
    state = FollowerState(
        3 * one, np.array([5e5, 1e4]), 500 * one, 3 * one, 3 * one, 1500 * one, 0 * one
    )
    # zero power asked: the power drops 20 kW a step (not 8), and stops at 0
    np.testing.assert_allclose(RLController(loaded)(state), [480_000.0, 0.0], atol=0.1)
    # and rises by the slower bound
    full = replace(loaded, biases=(np.array([10.0]),))
    np.testing.assert_allclose(RLController(full)(state), [508_000.0, 18_000.0])
    with pytest.raises(ConfigError, match="power_cut_rate_limit_w_s"):
        replace(loaded, power_rate_limit_w_s=0.0)  # a cut bound alone is refused


def test_a_policy_file_without_a_bound_is_unbounded() -> None:
    shipped = load_policy(REPO / "models" / "ddpg_paper")
    assert (
        "power_rate_limit_w_s"
        not in json.loads((REPO / "models" / "ddpg_paper" / "policy.json").read_text())["action"]
    )
    assert shipped.power_rate_limit_w_s == shipped.power_cut_rate_limit_w_s == 0.0
