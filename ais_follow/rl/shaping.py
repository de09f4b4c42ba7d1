"""The reward a policy learns from: the study's reward, scaled, with the shaping terms.

A pure function of arrays (numpy, or JAX inside the compiled training step), shared by the
stable-baselines3 wrapper and the JAX backend so that both learn from the same numbers.
"""

from __future__ import annotations

import numpy as np

from ais_follow.arrays import namespace
from ais_follow.rl.config import ShapingConfig
from ais_follow.sim.dynamics import VesselParams, coasting_closing_m
from ais_follow.sim.observation import FollowerState


def shaped_reward(
    shaping: ShapingConfig,
    vessel: VesselParams,
    reward: np.ndarray,
    unsafe: np.ndarray,
    state: FollowerState,
    power_rate_w_s: np.ndarray | None = None,
) -> np.ndarray:
    """The learning reward after a step.

    ``reward * reward_scale``, minus ``collision_penalty`` where the step collided or
    grounded, minus the coast-gap term where it is on
    (:class:`ais_follow.rl.config.ShapingConfig`): the coast gap is ``gap - D``
    (:func:`ais_follow.sim.observation.coast_gap_m`), ``D`` the distance closed while
    coasting; minus the power-rate term where it is on.

    Parameters
    ----------
    shaping
        The shaping settings.
    vessel
        The follower (for the coast gap).
    reward
        The environment's reward (the study's).
    unsafe
        Whether the step collided or grounded.
    state
        What the follower senses after the step.
    power_rate_w_s
        The engine power's change over the step, W/s (the step's ``power_rate_w_s``);
        needed where the power-rate term is on.
    """
    xp = namespace(reward, unsafe, *vars(state).values())
    shaped = xp.asarray(reward, float) * shaping.reward_scale
    shaped = shaped - xp.where(unsafe, shaping.collision_penalty, 0.0)
    if shaping.coast_gap_penalty > 0:
        closing = coasting_closing_m(vessel, state.speed_ms, state.leader_speed_ms, state.river)
        margin = shaping.coast_gap_margin_m + shaping.coast_gap_closing_share * closing
        shortfall = xp.clip((margin - (state.gap_m - closing)) / margin, 0.0, 1.0)
        shaped = shaped - shaping.coast_gap_penalty * shortfall
    if shaping.power_rate_penalty > 0:
        if power_rate_w_s is None:
            raise ValueError("the power-rate term needs the step's power_rate_w_s")
        limit = shaping.power_rate_limit_w_s
        excess = xp.clip((xp.abs(xp.asarray(power_rate_w_s, float)) - limit) / limit, 0.0, 1.0)
        shaped = shaped - shaping.power_rate_penalty * excess
    return shaped
