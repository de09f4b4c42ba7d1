"""The fixed-point coast guard's cap under numpy: one stacked evaluation against two.

Usage::

    .venv/bin/python benchmarks/guard.py [--batches 1,5,50,20000] [--seconds 2]

:func:`ais_follow.sim.simulator.coast_guard_cap_w` with ``fixed_point_cap`` takes the plain
cap at the present power and one ``FIXED_POINT_STEP`` above it. Under numpy it stacks the two
states and evaluates once. The baseline, run in the same process on the same states, is the
same formula from two calls of the plain cap (``tests/test_coast_guard.py`` checks that both
give the same values). Prints, per batch size, the calls/s of each and their ratio. Small
batches (one follower in the sine or Rhine case, five in the platoon, 50 variants) are bound
by the calls' Python overhead; large AR(1) batches by the arithmetic.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from ais_follow.rl.policy import load_policy
from ais_follow.sim.observation import FollowerState
from ais_follow.sim.simulator import FIXED_POINT_STEP, CoastGuard, coast_guard_cap_w

REPOSITORY = Path(__file__).resolve().parents[1]
KEPT_POLICY = REPOSITORY / "models" / "mix_closing_rate_m200_s15_b8_guard_coast_half"
"""The kept policy, whose guard (without its hold) is measured."""


def random_states(n: int, seed: int = 0) -> FollowerState:
    """``n`` follower states, many within the guard's band (SI units)."""
    rng = np.random.default_rng(seed)
    stream = rng.uniform(-1.0, 1.0, n)
    leader = stream + rng.uniform(2.0, 4.5, n)
    return FollowerState(
        speed_ms=leader + rng.uniform(-0.5, 1.0, n),
        power_w=rng.uniform(0.0, 1e6, n),
        gap_m=rng.uniform(150.0, 900.0, n),
        leader_speed_ms=leader,
        depth_below_keel_m=rng.uniform(1.0, 5.0, n),
        cross_section_m2=rng.uniform(800.0, 2500.0, n),
        stream_ms=stream,
        leader_accel_ms2=rng.normal(0.0, 0.05, n),
        leader_accel_filtered_ms2=rng.normal(0.0, 0.01, n),
    )


def two_calls_w(guard: CoastGuard, state: FollowerState) -> np.ndarray:
    """The fixed-point cap from two calls of the plain cap, W (the baseline)."""
    plain = replace(guard, fixed_point_cap=False)
    p_max = guard.vessel.p_max_w
    present = np.clip(state.power_w / p_max, 0.0, 1.0)
    share = coast_guard_cap_w(plain, state) / p_max
    above = replace(state, power_w=(present + FIXED_POINT_STEP) * p_max)
    slope = np.maximum((share - coast_guard_cap_w(plain, above) / p_max) / FIXED_POINT_STEP, 0.0)
    return np.minimum(share, np.clip(present + (share - present) / (1.0 + slope), 0.0, 1.0)) * p_max


def calls_per_second(call: Callable[[], object], seconds: float) -> float:
    """How often ``call`` runs per second, over at least ``seconds`` s (after one warm-up)."""
    call()
    count, started = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - started) < seconds:
        call()
        count += 1
    return count / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batches", default="1,5,50,20000", help="batch sizes, comma-separated")
    parser.add_argument("--seconds", type=float, default=2.0, help="time per measurement, s")
    args = parser.parse_args()
    kept = load_policy(KEPT_POLICY).coast_guard
    if kept is None or not kept.fixed_point_cap:
        raise SystemExit(f"{KEPT_POLICY} has no fixed-point coast guard")
    # without its hold: the hold's floor comes after the fixed point and costs both the same
    guard = replace(kept, hold_speed_ms=None, hold_time_s=None)
    print("batch | two calls (calls/s) | stacked (calls/s) | stacked / two calls")
    for n in (int(b) for b in args.batches.split(",")):
        state = random_states(n)
        np.testing.assert_allclose(
            coast_guard_cap_w(guard, state), two_calls_w(guard, state), rtol=1e-9, atol=1e-6
        )
        baseline = calls_per_second(lambda s=state: two_calls_w(guard, s), args.seconds)
        stacked = calls_per_second(lambda s=state: coast_guard_cap_w(guard, s), args.seconds)
        print(f"{n} | {baseline:,.0f} | {stacked:,.0f} | {stacked / baseline:.2f}")


if __name__ == "__main__":
    main()
