"""The chance that a controller passes issue 17's AR(1) targets on a fresh set of batches.

The Done-when checks the AR(1) scenario on three batches of 500 episodes at seeds chosen after
a policy is frozen, and some of its targets fail on a single episode in 1 500 (a grounding, a
gap below 100 m). One such set says little about the next. A large screening batch (say
20 000 episodes at a screening seed) holds many sets' worth of episodes, and the AR(1)
episodes of one world are independent draws whatever their seed, so the chance of a fresh
set passing is estimated from it:

- **Exact, for targets failed by single episodes** (collision or grounding, least gap, RMS
  power rate): with ``k`` failing episodes of ``N``, the chance is the hypergeometric chance
  that a set of ``ar1_batches`` x ``ar1_batch_episodes`` distinct episodes holds none of them.
- **Drawn sets, for the reward and for the targets together.** ``draws`` sets of distinct
  episodes are drawn from the pooled episodes, split into batches, and checked as
  :mod:`ais_follow.validation.targets` checks reports: every batch's mean study reward at
  least the baseline's on the same episodes and, for the targets together, no failing episode
  of the three above besides. The share of sets that pass is an unbiased estimate of the
  chance for sets drawn from the world (the drawn sets make an incomplete U-statistic);
  ``mc_se`` is its Monte-Carlo standard error. The targets together are checked on the same
  sets, so their correlation is kept (an episode that comes close may also earn reward).
- **Intervals.** The estimate also carries the screening batch's own sampling error. For a
  target failed by single episodes, ``k`` failing episodes in ``N``: the exact (Garwood)
  Poisson interval of the rate, as the chance of no failure in ``n`` episodes, ``exp(-n *
  rate)``; it stays honest at ``k = 0``, where any resampling of the episodes would give an
  interval of width 0. For the reward and for the targets together: the percentile interval
  over ``resamples`` bootstrap resamples of the episodes, each checked on ``resample_draws``
  sets. Where a single-episode target has no failing episode, that bootstrap interval does
  not carry its uncertainty: read its own row.

The functions are pure: :func:`pooled_episodes` pairs the controller's and the baseline's
episodes of validate reports, :func:`chance_table` estimates. The job
(:func:`ais_follow.validation.targets_job.pass_chance_report`) reads and writes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import special, stats

from ais_follow.errors import ConfigError
from ais_follow.validation.config import ChanceConfig
from ais_follow.validation.targets import TargetConfig, ValidationReport

COLUMNS = (
    "target",
    "requirement",
    "controller",
    "chance",
    "mc_se",
    "low",
    "high",
    "interval",
    "failing_episodes",
    "episodes",
)
"""The columns of the chance table (:func:`chance_table`), one row per target and controller."""

SINGLE_EPISODE_TARGETS = ("ar1_safe", "ar1_safe_avoidable", "ar1_min_gap", "ar1_rms_power_rate")
"""The targets a single episode fails; their chance is exact (:func:`chance_of_none`)."""

ALL_TARGETS = "ar1_all"
"""The row of the AR(1) targets together (the reward target only for the controller)."""


@dataclass(frozen=True)
class EpisodeFailures:
    """What each pooled AR(1) episode does to the targets, for one controller.

    Parameters
    ----------
    unsafe
        Collided or grounded.
    unsafe_avoidable
        Collided or grounded in an episode that zero power passes (``None``: the reports
        have no ``unavoidable`` column).
    below_min_gap
        Least gap below the target's, m.
    above_rms_power_rate
        RMS power rate above the target's, W/s.
    study_reward
        Mean study reward of the episode (the batch's is the mean over its episodes).
    keys
        Each episode's report seed (-1 where not recorded) and episode number, ``(N, 2)``
        (``None``: not known); two pools compare only over the same episodes.
    """

    unsafe: np.ndarray
    unsafe_avoidable: np.ndarray | None
    below_min_gap: np.ndarray
    above_rms_power_rate: np.ndarray
    study_reward: np.ndarray
    keys: np.ndarray | None = None


def episode_failures(
    episodes: pd.DataFrame, config: TargetConfig, keys: np.ndarray | None = None
) -> EpisodeFailures:
    """What each AR(1) episode does to the targets, from one metrics row per episode.

    ``episodes`` holds ``collided``, ``grounded``, ``min_gap_m`` (m),
    ``rms_power_rate_w_s`` (W/s) and ``mean_study_reward``, and may hold ``unavoidable``
    (validate's ``ar1_episodes.csv``, or the AR(1) rows of ``select``'s suite).
    """
    unsafe = ((episodes["collided"] > 0) | (episodes["grounded"] > 0)).to_numpy()
    avoidable = (
        unsafe & (episodes["unavoidable"] == 0).to_numpy() if "unavoidable" in episodes else None
    )
    rms = episodes["rms_power_rate_w_s"].to_numpy(float)
    return EpisodeFailures(
        unsafe=unsafe,
        unsafe_avoidable=avoidable,
        below_min_gap=(episodes["min_gap_m"] < config.ar1_min_gap_m).to_numpy(),
        above_rms_power_rate=np.isfinite(rms) & (rms > config.max_rms_power_rate_w_s),
        study_reward=episodes["mean_study_reward"].to_numpy(float),
        keys=keys,
    )


def pooled_episodes(
    reports: Sequence[ValidationReport], config: TargetConfig
) -> tuple[EpisodeFailures, EpisodeFailures | None, list[str]]:
    """The AR(1) episodes of the reports, pooled, for the controller and the baseline.

    A report whose seed another report already gave is skipped (its episodes are the same).
    The baseline's episodes are paired with the controller's by episode, report by report.

    Returns
    -------
    controller, baseline, names
        The controller's episodes; the baseline's in the same order (``None`` where a report
        did not run it); the reports pooled.

    Raises
    ------
    ConfigError
        Naming the report, where one has no AR(1) episodes of the controller or its baseline
        episodes do not match the controller's.
    """
    own_parts, base_parts, names, keys = [], [], [], []
    seen: set[int] = set()
    for report in reports:
        if report.seed is not None and report.seed in seen:
            continue
        if report.ar1_episodes is None:
            raise ConfigError(f"{report.name}: no ar1_episodes.csv (run validate with ar1)")
        table = report.ar1_episodes
        own = table[table["controller"] == config.controller].sort_values("episode")
        if own.empty:
            raise ConfigError(f"{report.name}: no AR(1) episodes of {config.controller!r}")
        if own["episode"].duplicated().any():
            raise ConfigError(
                f"{report.name}: AR(1) episode numbers repeat for {config.controller!r}"
            )
        base = table[table["controller"] == config.baseline].sort_values("episode")
        if base.empty:
            base = None
        elif base["episode"].to_list() != own["episode"].to_list():
            raise ConfigError(
                f"{report.name}: the {config.baseline!r} and {config.controller!r} AR(1) "
                "episodes differ; the reward is compared on the same episodes"
            )
        if report.seed is not None:
            seen.add(report.seed)
        own_parts.append(own)
        base_parts.append(base)
        names.append(report.name)
        seed = -1 if report.seed is None else report.seed
        keys.append(np.column_stack([np.full(len(own), seed), own["episode"].to_numpy(int)]))
    if not own_parts:
        raise ConfigError("the pass chance needs at least one validate report with AR(1) episodes")
    pooled_keys = np.concatenate(keys)
    controller = episode_failures(pd.concat(own_parts, ignore_index=True), config, pooled_keys)
    if any(part is None for part in base_parts):
        return controller, None, names
    baseline = episode_failures(pd.concat(base_parts, ignore_index=True), config, pooled_keys)
    return controller, baseline, names


def chance_of_none(failing: int, episodes: int, drawn: int) -> float:
    """The chance that ``drawn`` distinct episodes of ``episodes`` hold none of ``failing``.

    The hypergeometric probability ``C(N - k, n) / C(N, n)``: the exact value the drawn sets
    estimate for a target failed by single episodes.
    """
    if drawn > episodes:
        raise ConfigError(f"cannot draw {drawn} episodes from {episodes}")
    if failing > episodes - drawn:
        return 0.0
    log = (
        special.gammaln(episodes - failing + 1)
        - special.gammaln(episodes - failing - drawn + 1)
        - special.gammaln(episodes + 1)
        + special.gammaln(episodes - drawn + 1)
    )
    return float(math.exp(log))


def rate_interval(failing: int, episodes: int, drawn: int, level: float) -> tuple[float, float]:
    """The chance of no failure in ``drawn`` episodes over the Garwood interval of the rate.

    ``failing`` of ``episodes`` failed; the exact Poisson interval of their count, per episode,
    as ``exp(-drawn * rate)`` at its two ends (the high rate gives the low chance).
    """
    tail = (1.0 - level) / 2.0
    count_low = 0.0 if failing == 0 else stats.chi2.ppf(tail, 2 * failing) / 2.0
    count_high = stats.chi2.ppf(1.0 - tail, 2 * failing + 2) / 2.0
    return (
        float(math.exp(-drawn * count_high / episodes)),
        float(math.exp(-drawn * count_low / episodes)),
    )


def draw_sets(episodes: int, drawn: int, sets: int, rng: np.random.Generator) -> np.ndarray:
    """``sets`` rows of ``drawn`` distinct episode positions in ``[0, episodes)``."""
    if drawn > episodes:
        raise ConfigError(
            f"a set of {drawn} episodes cannot be drawn from {episodes}: run validate with "
            f"--episodes {drawn} or more (or pool reports at more seeds)"
        )
    return np.stack([rng.choice(episodes, size=drawn, replace=False) for _ in range(sets)])


def _set_passes(
    positions: np.ndarray,
    failing: np.ndarray | None,
    reward_margin: np.ndarray | None,
    batches: int,
) -> np.ndarray:
    """Whether each drawn set passes.

    A set passes with no failing episode (where ``failing`` is given) and every batch's mean
    reward margin at least 0 (where ``reward_margin`` is given).
    """
    passes = np.ones(len(positions), dtype=bool)
    if failing is not None:
        passes &= ~failing[positions].any(axis=1)
    if reward_margin is not None:
        passes &= (_batch_sums(positions, reward_margin, batches) >= 0).all(axis=1)
    return passes


def _batch_sums(positions: np.ndarray, reward_margin: np.ndarray, batches: int) -> np.ndarray:
    """Each drawn set's summed reward margin per batch, ``(sets, batches)``."""
    return reward_margin[positions].reshape(len(positions), batches, -1).sum(axis=2)


def _bootstrap(
    failing: np.ndarray | None,
    reward_margin: np.ndarray | None,
    batches: int,
    drawn: int,
    config: ChanceConfig,
    rng: np.random.Generator,
) -> tuple[float, float]:
    if config.resamples == 0:
        return math.nan, math.nan
    n = len(failing) if failing is not None else len(reward_margin)
    positions = draw_sets(n, drawn, config.resample_draws, rng)
    chances = []
    for _ in range(config.resamples):
        resample = rng.integers(0, n, size=n)
        chances.append(_set_passes(resample[positions], failing, reward_margin, batches).mean())
    tail = (1.0 - config.level) / 2.0
    low, high = np.quantile(chances, [tail, 1.0 - tail])
    return float(low), float(high)


def chance_table(
    controller: EpisodeFailures,
    baseline: EpisodeFailures | None,
    targets: TargetConfig,
    config: ChanceConfig,
    baseline_rows: bool = True,
) -> pd.DataFrame:
    """The chance of passing each AR(1) target, and all of them together, on a fresh set.

    Parameters
    ----------
    controller, baseline
        The pooled episodes (:func:`pooled_episodes`); the baseline in the same episodes, or
        ``None`` (then no reward target, and no baseline rows).
    targets
        The Done-when's thresholds and batch sizes.
    config
        Draws, resamples, level and seed.
    baseline_rows
        Also the baseline's own chances (``False``: the baseline only for the reward
        target; the controller's rows are the same either way, as they are drawn first).

    Returns
    -------
    pandas.DataFrame
        :data:`COLUMNS`: per target and controller the estimated ``chance``, its Monte-Carlo
        standard error ``mc_se``, the interval (``low``, ``high``; ``interval`` says which
        kind), the failing episodes (for the reward: the batches of one drawn set that fall
        short, on average) and the episodes pooled.
    """
    batches, size = targets.ar1_batches, targets.ar1_batch_episodes
    drawn = batches * size
    n = len(controller.unsafe)
    rng = np.random.default_rng(config.seed)
    positions = draw_sets(n, drawn, config.draws, rng)
    rows: list[dict[str, object]] = []
    runs = [(targets.controller, controller)]
    if baseline is not None and baseline_rows:
        runs.append((targets.baseline, baseline))
    for name, failures in runs:
        compared = baseline if name == targets.controller else None  # the reward: its own only
        for target, (failing, margin) in _target_inputs(failures, compared).items():
            if target in SINGLE_EPISODE_TARGETS:
                count = int(failing.sum())
                interval = rate_interval(count, n, drawn, config.level)
                chance = chance_of_none(count, n, drawn)
                row = _chance_row(target, name, chance, 0, interval, "Poisson (Garwood)")
                rows.append(row | {"failing_episodes": float(count), "episodes": n})
                continue
            chance = float(_set_passes(positions, failing, margin, batches).mean())
            interval = _bootstrap(failing, margin, batches, drawn, config, rng)
            row = _chance_row(target, name, chance, config.draws, interval, "bootstrap")
            if target == "ar1_reward":
                short = (_batch_sums(positions, margin, batches) < 0).sum(axis=1).mean()
                rows.append(row | {"failing_episodes": float(short), "episodes": n})
            else:
                rows.append(
                    row
                    | {"failing_episodes": float(failing.sum()), "episodes": n}
                    | {"requirement": _all_requirement(targets, with_reward=margin is not None)}
                )
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    said = requirements(targets)
    table["requirement"] = table["requirement"].fillna(table["target"].map(said))
    return table


def _all_requirement(targets: TargetConfig, with_reward: bool) -> str:
    reward = f" and (against the {targets.baseline}) ar1_reward" if with_reward else ""
    return f"ar1_safe, ar1_min_gap, ar1_rms_power_rate{reward} together, on the same sets"


def _chance_row(
    target: str,
    controller: str,
    chance: float,
    draws: int,
    interval: tuple[float, float],
    kind: str,
) -> dict[str, object]:
    """One row; ``draws`` the sets the chance was estimated on (0: it is exact)."""
    return {
        "target": target,
        "controller": controller,
        "chance": chance,
        "mc_se": math.sqrt(chance * (1.0 - chance) / draws) if draws else 0.0,
        "low": interval[0],
        "high": interval[1],
        "interval": kind if math.isfinite(interval[0]) else "none",
    }


def requirements(targets: TargetConfig) -> dict[str, str]:
    """What each row's target asks of a fresh set, in words."""
    sets = f"{targets.ar1_batches} batches of {targets.ar1_batch_episodes}"
    return {
        "ar1_safe": f"no collision or grounding in {sets}",
        "ar1_safe_avoidable": "the same in the episodes zero power passes (not a Done-when target)",
        "ar1_min_gap": (
            f"least gap at least {targets.ar1_min_gap_m:g} m in every episode of {sets}"
        ),
        "ar1_rms_power_rate": (
            f"RMS power rate at most {targets.max_rms_power_rate_w_s / 1000:g} kW/s in every "
            f"episode of {sets} (the AR(1) part of rms_power_rate)"
        ),
        "ar1_reward": f"mean study reward at least the {targets.baseline}'s in each of {sets}",
    }


def chance_markdown(table: pd.DataFrame, names: Sequence[str], targets: TargetConfig) -> str:
    """``pass_chance.md``: the reports pooled, then one line per target and controller."""
    episodes = int(table["episodes"].iloc[0])
    lines = [
        "# Chance of passing issue 17's AR(1) targets on a fresh set",
        "",
        f"{episodes} AR(1) episodes pooled from: " + ", ".join(f"`{n}`" for n in names) + ".",
        f"A set is {targets.ar1_batches} batches of {targets.ar1_batch_episodes} episodes.",
        "",
        "| target | controller | chance | interval | kind | failing episodes | requirement |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for _, row in table.iterrows():
        interval = f"{row['low']:.3f} to {row['high']:.3f}" if math.isfinite(row["low"]) else "n/a"
        failing = (
            f"{row['failing_episodes']:.2f} batches a set"
            if row["target"] == "ar1_reward"
            else f"{int(row['failing_episodes'])} of {int(row['episodes'])}"
        )
        se = "exact" if row["target"] in SINGLE_EPISODE_TARGETS else f"± {row['mc_se']:.3f}"
        chance = f"{row['chance']:.3f} ({se})"
        lines.append(
            f"| {row['target']} | {row['controller']} | {chance} | {interval} | "
            f"{row['interval']} | {failing} | {row['requirement']} |"
        )
    return "\n".join(lines) + "\n"


VERSUS_COLUMNS = ("target", "chance", "other_chance", "difference", "mc_se", "low", "high")
"""The columns of the comparison of two controllers (:func:`versus_table`)."""


def _target_inputs(
    failures: EpisodeFailures, baseline: EpisodeFailures | None
) -> dict[str, tuple[np.ndarray | None, np.ndarray | None]]:
    """Per target, the failing episodes and the reward margin a drawn set is checked on."""
    margin = None if baseline is None else failures.study_reward - baseline.study_reward
    any_failing = failures.unsafe | failures.below_min_gap | failures.above_rms_power_rate
    inputs: dict[str, tuple[np.ndarray | None, np.ndarray | None]] = {
        "ar1_safe": (failures.unsafe, None),
        "ar1_safe_avoidable": (failures.unsafe_avoidable, None),
        "ar1_min_gap": (failures.below_min_gap, None),
        "ar1_rms_power_rate": (failures.above_rms_power_rate, None),
        "ar1_reward": (None, margin),
        ALL_TARGETS: (any_failing, margin),
    }
    return {
        target: pair
        for target, pair in inputs.items()
        if not (target == "ar1_safe_avoidable" and pair[0] is None)
        and not (target == "ar1_reward" and margin is None)
    }


def versus_table(
    first: tuple[EpisodeFailures, EpisodeFailures | None],
    second: tuple[EpisodeFailures, EpisodeFailures | None],
    targets: TargetConfig,
    config: ChanceConfig,
) -> pd.DataFrame:
    """The difference of two controllers' chances of passing, on the same drawn sets.

    Both pools must hold the same episodes (report seeds and episode numbers, in order): each
    drawn set is checked for both, and each bootstrap resample of the episodes is the same
    for both, so the interval of the difference is the paired one, far narrower than the two
    intervals side by side. A target failed by single episodes with no failing episode in
    either pool has a difference of 0 and an interval of width 0 (read :func:`chance_table`).

    Parameters
    ----------
    first, second
        Each the controller's and its baseline's pooled episodes (:func:`pooled_episodes`);
        the reward target and the targets together compare only where both have a baseline.
    targets, config
        As :func:`chance_table`.

    Returns
    -------
    pandas.DataFrame
        :data:`VERSUS_COLUMNS`: each target's chance for the first and the second on the drawn
        sets, their difference (first minus second), its Monte-Carlo standard error and its
        paired bootstrap interval (NaN with ``resamples = 0``).

    Raises
    ------
    ConfigError
        If the two pools are not the same episodes.
    """
    a, b = first[0], second[0]
    if a.keys is None or b.keys is None or not np.array_equal(a.keys, b.keys):
        raise ConfigError(
            "the two controllers are compared on the same AR(1) episodes: give reports at the "
            "same seeds, with the same episodes, in the same order"
        )
    batches, drawn = targets.ar1_batches, targets.ar1_batches * targets.ar1_batch_episodes
    n = len(a.unsafe)
    rng = np.random.default_rng(config.seed)
    positions = draw_sets(n, drawn, config.draws, rng)
    resample_positions = draw_sets(n, drawn, config.resample_draws, rng)
    resamples = [rng.integers(0, n, size=n) for _ in range(config.resamples)]
    inputs_a, inputs_b = _target_inputs(*first), _target_inputs(*second)
    tail = (1.0 - config.level) / 2.0
    rows = []
    for target in [t for t in inputs_a if t in inputs_b]:
        passes_a = _set_passes(positions, *inputs_a[target], batches)
        passes_b = _set_passes(positions, *inputs_b[target], batches)
        paired = passes_a.astype(float) - passes_b.astype(float)
        differences = [
            _set_passes(r[resample_positions], *inputs_a[target], batches).mean()
            - _set_passes(r[resample_positions], *inputs_b[target], batches).mean()
            for r in resamples
        ]
        low, high = (
            np.quantile(differences, [tail, 1.0 - tail]) if differences else (math.nan, math.nan)
        )
        rows.append(
            {
                "target": target,
                "chance": float(passes_a.mean()),
                "other_chance": float(passes_b.mean()),
                "difference": float(paired.mean()),
                "mc_se": float(paired.std() / math.sqrt(config.draws)),
                "low": float(low),
                "high": float(high),
            }
        )
    return pd.DataFrame(rows, columns=list(VERSUS_COLUMNS))


def versus_markdown(table: pd.DataFrame, names: Sequence[str], other: Sequence[str]) -> str:
    """The comparison's section of ``pass_chance.md``."""
    lines = [
        "",
        "## Against " + ", ".join(f"`{n}`" for n in other),
        "",
        "The chances on the same drawn sets, the difference (first minus second) and its "
        "paired interval:",
        "",
        f"| target | {', '.join(names)} | {', '.join(other)} | difference | interval |",
        "| --- | --- | --- | --- | --- |",
    ]
    for _, row in table.iterrows():
        finite = math.isfinite(row["low"])
        interval = f"{row['low']:+.3f} to {row['high']:+.3f}" if finite else "n/a"
        lines.append(
            f"| {row['target']} | {row['chance']:.3f} | {row['other_chance']:.3f} | "
            f"{row['difference']:+.3f} (± {row['mc_se']:.3f}) | {interval} |"
        )
    return "\n".join(lines) + "\n"
