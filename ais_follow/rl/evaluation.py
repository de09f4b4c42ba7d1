"""Held-back evaluation of a policy and the safety-first rule that picks the best one."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ais_follow.sim.observation import ObservationSpec
from ais_follow.sim.rollout import evaluate_rollout
from ais_follow.sim.simulator import EnvConfig


def evaluate(
    policy: Callable[[np.ndarray], np.ndarray], env_config: EnvConfig, episodes: int, seed: int
) -> dict[str, float]:
    """Run ``episodes`` held-back episodes at once (batched) and summarise them.

    Returns
    -------
    dict
        ``mean_return`` (the study's reward, unshaped), ``collisions``, ``groundings``,
        ``min_gap_m``, ``min_time_gap_s``, ``rms_power_rate_w_s`` (all over the episodes; the
        power rate leaves out the first step, whose change is from the study's ``P_0 = 0``);
        see :func:`ais_follow.sim.rollout.summarise`.
    """
    spec = ObservationSpec.from_env(env_config)
    return evaluate_rollout(env_config, lambda state: policy(spec.build(state)), episodes, seed)


def _rank(result: dict[str, float], comfort_limit_w_s: float) -> tuple[float, bool, float]:
    unsafe = result["collisions"] + result["groundings"]
    return unsafe, result["rms_power_rate_w_s"] > comfort_limit_w_s, -result["mean_return"]


def better(
    candidate: dict[str, float],
    best: dict[str, float] | None,
    comfort_limit_w_s: float = math.inf,
) -> bool:
    """The safety-first rule for the best policy.

    Fewer collisions + groundings first; then an RMS power change rate within
    ``comfort_limit_w_s`` (W/s); then a higher mean return.
    """
    if best is None:
        return True
    return _rank(candidate, comfort_limit_w_s) < _rank(best, comfort_limit_w_s)
