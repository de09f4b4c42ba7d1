"""The IDM in the actor's place (experiments/idm_behind_guard.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ais_follow.reward.function import RewardConfig
from ais_follow.rl.policy import NumpyActor
from ais_follow.sim.observation import FollowerState, ObservationSpec
from ais_follow.sim.simulator import rate_limited_power_w
from ais_follow.validation.controllers import IDMController, IDMParams
from ais_follow.validation.scenarios import validation_world
from tests.conftest import experiment, guarded_world

WORLD = validation_world(RewardConfig())
ENV = guarded_world(47.5)


def _actor() -> NumpyActor:
    spec = ObservationSpec.from_env(ENV)
    actor = NumpyActor(weights=(np.zeros((1, spec.size)),), biases=(np.array([-10.0]),))
    return replace(actor.with_environment(ENV), observation=spec)


def _state() -> FollowerState:
    """Followers at 5.5 m/s, 0.2 MW, from 600 m to 3 km behind leaders at 2 m/s."""
    gap = np.array([600.0, 800.0, 1200.0, 3000.0])
    one = np.ones_like(gap)
    return FollowerState(5.5 * one, 2e5 * one, gap, 2.0 * one, 3.0 * one, 1200.0 * one, 0.5 * one)


def test_the_idm_asks_and_the_guard_caps_within_the_bound() -> None:
    module = experiment("idm_behind_guard")
    actor, state = _actor(), _state()
    law = module.controller(actor, 50.0, 5.5, 25.0)
    assert law.actor.coast_guard.time_gap_s == 25.0
    idm = IDMController(WORLD.vessel, IDMParams(time_gap_s=50.0, desired_speed_ms=5.5))
    asked = idm(state)
    cap = law.actor.guard_cap_w(state)
    assert (cap < asked).any()  # the guard binds for some
    assert (cap >= asked).any()  # and not for others
    expected = rate_limited_power_w(np.minimum(asked, cap), state.power_w, 8000.0, 1.0, 12000.0)
    np.testing.assert_allclose(law(state), expected)
    alone = module.controller(actor, 50.0, 5.5, 0.0)
    assert alone.name == "idm_bounded"
    bounded = rate_limited_power_w(asked, state.power_w, 8000.0, 1.0, 12000.0)
    np.testing.assert_allclose(alone(state), bounded)


def test_a_policy_without_a_guard_is_refused() -> None:
    module = experiment("idm_behind_guard")
    with pytest.raises(SystemExit, match="no coast guard"):
        module.controller(replace(_actor(), coast_guard=None), 50.0, 5.5, 25.0)
