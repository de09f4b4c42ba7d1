r"""What a different AR(1) stream would do to the AR(1) targets: the owners' question, measured.

The fixed validation world runs the study's stream process (Table 2: ``c`` 0, ``phi`` 0.993
per s, variance 0.030 m^2/s^2), whose stationary standard deviation is 1.47 m/s: it reaches
about +-4.5 m/s and turns by some 2 m/s (one standard deviation) within 300 s. Issue 17's
AR(1) targets (no collision or grounding in 3 x 500 episodes, every least gap at least 100 m,
RMS power rate at most 10 kW/s, the batch reward at least the IDM's) are far from reachable
there for any controller. This script runs the AR(1) scenario in the fixed world and in
worlds whose stream alone is changed, each given as ``FACTOR:PHI``: the stationary standard
deviation is ``FACTOR`` times the study's and ``phi`` is ``PHI`` (the innovation variance
follows, ``(FACTOR * 1.47)^2 * (1 - PHI^2)``; the mean stays 0). Nothing else changes: the
leader, depth and cross-section processes, the depth floor, the vessel and the start are
the fixed world's, and every world draws the same random numbers. Per world and controller
it writes the chance that a fresh set of 3 x 500 episodes passes each target
(:func:`ais_follow.validation.pass_chance.chance_table`, the estimate ``aisfollow
pass-chance`` makes) with the counts behind it::

    python experiments/stream_whatif.py --policy models/ddpg_paper \
        --streams 1:0.993,0.5:0.993,1:0.998,0.5:0.998 \
        --episodes 6000 --seed 2100000 --out reports/stream_whatif

The IDM (time gap at the study law's mode, as validate runs it) is always run: it is the
reward target's baseline. Zero power is run once per world, for the episodes no controller
passes (``unavoidable``). Pick a screening seed, not one to report. Each world's validate
report is kept in ``--out/<world>``; the table in ``whatif.csv`` and ``whatif.md``.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import pandas as pd

from ais_follow.atomic import atomic_path, write_text_atomic
from ais_follow.errors import ConfigError
from ais_follow.events.job import DEFAULT_PROFILE
from ais_follow.reward.function import RewardConfig
from ais_follow.river.profile import load_profile
from ais_follow.rl.policy import load_policy
from ais_follow.sim.processes import AR1
from ais_follow.sim.simulator import EnvConfig
from ais_follow.validation.config import ChanceConfig
from ais_follow.validation.controllers import Controller, IDMController, IDMParams, RLController
from ais_follow.validation.job import validate
from ais_follow.validation.pass_chance import chance_table, episode_failures
from ais_follow.validation.scenarios import validation_world
from ais_follow.validation.targets import TargetConfig

IDM_NAME = "idm"
"""The IDM's controller name in every world's report."""

SWING_S = 300.0
"""The horizon of the stream's typical swing reported per world, s."""

TARGETS = ("ar1_safe", "ar1_safe_avoidable", "ar1_min_gap", "ar1_rms_power_rate", "ar1_reward")
"""The chance table's targets reported per controller (with ``ar1_all``, all together)."""


def stream_process(study: AR1, std_factor: float, phi: float) -> AR1:
    """The study's stream process with its standard deviation scaled and ``phi`` replaced.

    Parameters
    ----------
    study
        The fixed world's stream process (mean 0), m/s.
    std_factor
        The new stationary standard deviation over the study's (> 0).
    phi
        The new autoregressive parameter per step, in (0, 1).

    Returns
    -------
    AR1
        ``c`` as the study's (0: the mean stays 0), ``phi``, and the innovation variance
        ``(std_factor * std)^2 * (1 - phi^2)``, m^2/s^2.
    """
    if std_factor <= 0.0 or not 0.0 < phi < 1.0:
        raise ConfigError(f"a stream needs FACTOR > 0 and 0 < PHI < 1, got {std_factor}:{phi}")
    if study.c != 0.0:
        raise ConfigError("only a stream process of mean 0 is scaled here")
    std = std_factor * study.std
    return AR1(study.c, phi, std**2 * (1.0 - phi**2))


def swing_std(process: AR1, dt_s: float, horizon_s: float = SWING_S) -> float:
    """The standard deviation of the stationary process's change over ``horizon_s``, m/s.

    ``std * sqrt(2 (1 - phi^k))`` with ``k = horizon_s / dt_s`` steps.
    """
    steps = horizon_s / dt_s
    return process.std * math.sqrt(2.0 * (1.0 - process.phi**steps))


def parse_streams(text: str) -> list[tuple[float, float]]:
    """``FACTOR:PHI`` pairs, comma-separated (``1:0.993`` is the fixed world)."""
    pairs = []
    for item in (part.strip() for part in text.split(",")):
        if not item:
            continue
        factor, sep, phi = item.partition(":")
        if not sep:
            raise ConfigError(f"--streams: {item!r} is not FACTOR:PHI")
        try:
            pairs.append((float(factor), float(phi)))
        except ValueError as error:
            raise ConfigError(f"--streams: {item!r} is not FACTOR:PHI ({error})") from None
    if not pairs:
        raise ConfigError("--streams: no FACTOR:PHI given")
    return pairs


def world_name(std_factor: float, phi: float) -> str:
    """A world's folder name: ``stream_std<factor>_phi<phi>``."""
    return f"stream_std{std_factor:g}_phi{phi:g}"


def stream_world(base: EnvConfig, std_factor: float, phi: float) -> EnvConfig:
    """``base`` with only its stream process changed (:func:`stream_process`)."""
    stream = stream_process(base.processes.stream, std_factor, phi)
    return replace(base, processes=replace(base.processes, stream=stream))


def world_rows(
    name: str,
    world: EnvConfig,
    episodes: pd.DataFrame,
    controllers: list[str],
    targets: TargetConfig,
    chance: ChanceConfig,
) -> list[dict[str, float | int | str]]:
    """One row per controller of one world: the stream, the counts and the chances.

    ``episodes`` is the world's ``ar1_episodes`` table (the IDM's among them).
    """
    base = episodes[episodes["controller"] == IDM_NAME].sort_values("episode")
    stream = world.processes.stream
    rows: list[dict[str, float | int | str]] = []
    for controller in controllers:
        own = episodes[episodes["controller"] == controller].sort_values("episode")
        is_idm = controller == IDM_NAME
        table = chance_table(
            episode_failures(own, targets),
            None if is_idm else episode_failures(base, targets),
            replace(targets, controller=controller, baseline="none" if is_idm else IDM_NAME),
            chance,
            baseline_rows=False,
        )
        table = table[table["controller"] == controller].set_index("target")
        row: dict[str, float | int | str] = {
            "world": name,
            "stream_phi": stream.phi,
            "stream_std_ms": stream.std,
            "stream_swing_300s_ms": swing_std(stream, world.dt_s),
            "controller": controller,
            "episodes": len(own),
            "unavoidable": int(own["unavoidable"].sum()),
            "collided": int((own["collided"] > 0).sum()),
            "grounded": int((own["grounded"] > 0).sum()),
            "below_min_gap": int((own["min_gap_m"] < targets.ar1_min_gap_m).sum()),
            "least_gap_m": float(own["min_gap_m"].min()),
            "mean_study_reward": float(own["mean_study_reward"].mean()),
        }
        for target in (*TARGETS, "ar1_all"):
            if target in table.index:
                row[f"chance_{target}"] = float(table.loc[target, "chance"])
        row["chance_ar1_all_low"] = float(table.loc["ar1_all", "low"])
        row["chance_ar1_all_high"] = float(table.loc["ar1_all", "high"])
        rows.append(row)
    return rows


def markdown(table: pd.DataFrame) -> str:
    """``table`` as a markdown table (floats to 3 significant figures, rewards to 6)."""
    lines = ["| " + " | ".join(table.columns) + " |", "|" + " --- |" * len(table.columns)]
    for _, row in table.iterrows():
        cells = []
        for column in table.columns:
            value = row[column]
            if isinstance(value, float):
                digits = ".6g" if column == "mean_study_reward" else ".3g"
                cells.append(format(value, digits))
            else:
                cells.append(str(value))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _controllers(policies: list[Path], world: EnvConfig) -> list[Controller]:
    """RL controllers named by their folders, then the IDM as validate runs it."""
    chosen: list[Controller] = [RLController(load_policy(p), name=p.name) for p in policies]
    params = IDMParams(time_gap_s=world.reward.mode_s)
    return [*chosen, IDMController(world.vessel, params, name=IDM_NAME)]


def main(argv: list[str]) -> None:
    """Run the AR(1) scenario in every world and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", type=Path, action="append", default=[])
    parser.add_argument("--streams", default="1:0.993", help="FACTOR:PHI, comma-separated")
    parser.add_argument("--episodes", type=int, default=6000)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--draws", type=int, default=ChanceConfig.draws)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    targets = TargetConfig()
    chance = ChanceConfig(draws=args.draws)
    fixed = validation_world(RewardConfig())
    profile = load_profile(DEFAULT_PROFILE)
    controllers = _controllers(args.policy, fixed)
    names = [c.name for c in controllers]
    if len(set(names)) < len(names):
        raise SystemExit(f"two controllers share a name (policy folders alike?): {names}")
    rows = []
    for std_factor, phi in parse_streams(args.streams):
        name = world_name(std_factor, phi)
        world = stream_world(fixed, std_factor, phi)
        report = args.out / name
        validate(
            controllers,
            report,
            config=world,
            profile=profile,
            scenarios=("ar1",),
            episodes=args.episodes,
            seed=args.seed,
        )
        episodes = pd.read_parquet(report / "ar1_episodes.parquet")
        rows += world_rows(name, world, episodes, names, targets, chance)
        print(f"{name}: done", flush=True)
    table = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    with atomic_path(args.out / "whatif.csv") as tmp:
        table.to_csv(tmp, index=False)
    text = markdown(table)
    write_text_atomic(args.out / "whatif.md", text + "\n")
    print(text)


if __name__ == "__main__":
    main(sys.argv[1:])
