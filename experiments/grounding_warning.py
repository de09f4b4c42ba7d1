r"""Could the AR(1) groundings be avoided with warning? Cut the engine W seconds before each.

``aisfollow validate`` counts an AR(1) episode as ``unavoidable`` when the follower grounds or
collides even at zero power from the start. That leaves out what a controller could do with
some warning. This script runs a policy over the AR(1) episodes as it is, finds the episodes
it grounds in and when, then runs the same episodes again with the engine cut to 0 W at once
``W`` seconds before each grounding (the policy drives until then; an instant cut, no rate
bound: the most a follower can do with that much warning). The processes of the world do
not depend on the follower, so each episode's leader, depth, cross-section and stream are
the same as before. Per warning it prints how many of the groundings are still groundings::

    python experiments/grounding_warning.py models/mix_closing_rate_m200_s15_b8_guard_coast_half \
        --warnings 10,30,60,120 --seed 2100000 --episodes 20000 --out reports/grounding_warning

``--failure min_gap`` asks the same of the episodes whose least gap falls below ``--min-gap``
(the Done-when's 100 m): the engine is cut W seconds before the gap first falls below it, and
an episode still fails where its least gap stays below. Its first row cuts at the first step
(zero power throughout): at zero power the gap is at every step the largest any controller
can keep, so an episode that fails even so fails for every controller::

    python experiments/grounding_warning.py models/x --failure min_gap --warnings 10,30,60 \
        --seed 2100001 --episodes 20000 --out reports/gap_warning

Each run is a full batch of ``--episodes`` (the draws depend on the batch), about two to three
minutes for 20 000. Pick a screening seed, not one to report. Writes ``warning.csv``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ais_follow.atomic import atomic_path
from ais_follow.reward.function import RewardConfig
from ais_follow.sim.observation import FollowerState
from ais_follow.validation.controllers import (
    Controller,
    GuardTrace,
    guard_trace,
    reset_controller,
)
from ais_follow.validation.job import run_ar1
from ais_follow.validation.scenarios import validation_world
from ais_follow.validation.selection import policy_controller


@dataclass
class CutAt:
    """``inner`` until each episode's step ``cut_step``, then 0 W (``inf``: never cut).

    Parameters
    ----------
    inner
        The controller that drives until the cut.
    cut_step
        Per episode, the step (0-based, one call a step) from which the engine is at 0 W.
    """

    inner: Controller
    cut_step: np.ndarray
    name: str = "cut"
    _calls: int = field(default=0, init=False)

    def reset(self) -> None:
        """Start a run afresh (and the inner controller with it)."""
        self._calls = 0
        reset_controller(self.inner)

    @property
    def last_guard_trace(self) -> GuardTrace | None:
        """The inner controller's trace of its last call (what it asked for before any cut)."""
        return guard_trace(self.inner)

    def __call__(self, state: FollowerState) -> np.ndarray:
        """The inner controller's power, 0 W in the episodes already cut."""
        power = np.asarray(self.inner(state), float)
        cut = self._calls >= self.cut_step
        self._calls += 1
        return np.where(cut, 0.0, power)


def first_steps(steps: pd.DataFrame, rows: pd.Series, episodes: int, dt_s: float) -> np.ndarray:
    """Per episode the 0-based step of its first row where ``rows`` holds (``inf``: none)."""
    first = steps[rows.to_numpy(bool)].groupby("episode")["time_s"].min()
    out = np.full(episodes, np.inf)
    out[first.index.to_numpy()] = np.round(first.to_numpy() / dt_s) - 1
    return out


def grounding_steps(steps: pd.DataFrame, episodes: int, dt_s: float) -> np.ndarray:
    """Per episode the 0-based step whose end grounds the follower (``inf``: none)."""
    return first_steps(steps, steps["grounded"].astype(bool), episodes, dt_s)


def first_below_steps(
    steps: pd.DataFrame, episodes: int, dt_s: float, min_gap_m: float
) -> np.ndarray:
    """Per episode the 0-based step at whose end the gap is first below ``min_gap_m`` (m).

    ``inf`` where it never is.
    """
    return first_steps(steps, steps["gap_m"] < min_gap_m, episodes, dt_s)


def failure_steps(
    steps: pd.DataFrame, episodes: int, dt_s: float, failure: str, min_gap_m: float
) -> np.ndarray:
    """Per episode the step of the ``failure`` (``grounding`` or ``min_gap``; ``inf``: none)."""
    if failure == "grounding":
        return grounding_steps(steps, episodes, dt_s)
    return first_below_steps(steps, episodes, dt_s, min_gap_m)


def main(argv: list[str]) -> None:
    """Run the policy, then the cuts, and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", type=Path)
    parser.add_argument("--warnings", default="10,30,60,120", help="comma-separated, s")
    parser.add_argument("--seed", type=int, required=True, help="a screening seed")
    parser.add_argument("--episodes", type=int, default=20000)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--failure", choices=("grounding", "min_gap"), default="grounding")
    parser.add_argument("--min-gap", type=float, default=100.0, help="with min_gap, m")
    args = parser.parse_args(argv)
    warnings_s = [float(w) for w in args.warnings.split(",") if w]
    if args.failure == "min_gap":
        warnings_s = [np.inf, *warnings_s]  # zero power throughout: what no controller avoids
    config = validation_world(RewardConfig())

    def failures_of(controller: Controller) -> np.ndarray:
        steps = run_ar1(config, controller, args.episodes, args.seed)
        return failure_steps(steps, args.episodes, config.dt_s, args.failure, args.min_gap)

    failed_at = failures_of(policy_controller(args.policy))
    failed = np.flatnonzero(np.isfinite(failed_at))
    rows = [{"warning_s": np.nan, "failures": len(failed), "episodes": "as is"}]
    for warning in warnings_s:
        cut = np.full(args.episodes, np.inf)  # the episodes that pass: never cut
        cut[failed] = np.maximum(failed_at[failed] - warning / config.dt_s, 0.0)
        still = np.flatnonzero(np.isfinite(failures_of(CutAt(policy_controller(args.policy), cut))))
        left = sorted(set(still.tolist()) & set(failed.tolist()))
        rows.append({"warning_s": warning, "failures": len(left), "episodes": left})
        print(f"cut {warning:g} s before: {len(left)} of {len(failed)} still fail {left}")
    table = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out / "warning.csv") as tmp:
        table.to_csv(tmp, index=False)
    print(table.to_string(index=False))


if __name__ == "__main__":
    main(sys.argv[1:])
