r"""What other AR(1) processes would do to the AR(1) targets: the owners' question, measured.

The fixed validation world runs the study's AR(1) processes (Table 2). Issue 17's AR(1)
targets (no collision or grounding in 3 x 500 episodes, every least gap at least 100 m, RMS
power rate at most 10 kW/s, the batch reward at least the IDM's) are far from reachable there
for any controller. This script runs the AR(1) scenario in the fixed world and in worlds
whose processes are changed, to show which process stands between a controller and which
target. A world is a comma-separated list of ``PROCESS=FACTOR:PHI`` changes (``fixed``: none),
worlds are separated by ``;``. ``PROCESS`` is one of ``stream``, ``leader_speed``,
``depth_below_keel`` and ``cross_section``; its stationary standard deviation becomes
``FACTOR`` times the study's and its ``phi`` becomes ``PHI``, its stationary mean staying the
study's (``c = mean (1 - PHI)``, innovation variance ``(FACTOR std)^2 (1 - PHI^2)``). Nothing
else changes: the bounds (the leader's 2 m/s through the water, the depth floor), the vessel
and the start are the fixed world's, and every world draws the same random numbers. Per world
and controller it writes the counts and the chance that a fresh set of 3 x 500 episodes
passes each target (:func:`ais_follow.validation.pass_chance.chance_table`, the estimate
``aisfollow pass-chance`` makes)::

    python experiments/process_whatif.py --policy models/ddpg_paper \
        --worlds "fixed;stream=0.5:0.998;leader_speed=1:0.998,depth_below_keel=1:0.99" \
        --episodes 6000 --seed 2100000 --out reports/process_whatif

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
"""The horizon of a process's typical swing reported per world, s (:func:`swing_std`)."""

TARGETS = ("ar1_safe", "ar1_safe_avoidable", "ar1_min_gap", "ar1_rms_power_rate", "ar1_reward")
"""The chance table's targets reported per controller (with ``ar1_all``, all together)."""


PROCESSES = ("stream", "leader_speed", "depth_below_keel", "cross_section")
"""The AR(1) processes of :class:`ais_follow.sim.processes.ProcessConfig` a world may change."""


def scaled_process(study: AR1, std_factor: float, phi: float) -> AR1:
    """``study`` with its standard deviation scaled and ``phi`` replaced, its mean kept.

    Parameters
    ----------
    study
        One of the fixed world's processes (in its own unit: m/s, m or m^2).
    std_factor
        The new stationary standard deviation over the study's (> 0).
    phi
        The new autoregressive parameter per step, in (0, 1).

    Returns
    -------
    AR1
        ``c = mean (1 - phi)``, ``phi``, and the innovation variance
        ``(std_factor * std)^2 * (1 - phi^2)``.
    """
    if std_factor <= 0.0 or not 0.0 < phi < 1.0:
        raise ConfigError(f"a process needs FACTOR > 0 and 0 < PHI < 1, got {std_factor}:{phi}")
    std = std_factor * study.std
    return AR1(study.mean * (1.0 - phi), phi, std**2 * (1.0 - phi**2))


def swing_std(process: AR1, dt_s: float, horizon_s: float = SWING_S) -> float:
    """The standard deviation of the stationary process's change over ``horizon_s``.

    ``std * sqrt(2 (1 - phi^k))`` with ``k = horizon_s / dt_s`` steps, in the process's unit
    (m/s for the stream and the leader's speed).
    """
    steps = horizon_s / dt_s
    return process.std * math.sqrt(2.0 * (1.0 - process.phi**steps))


Change = tuple[str, float, float]
"""One process change: the process's name, the factor on its std, its new ``phi``."""


def parse_worlds(text: str) -> list[list[Change]]:
    """Worlds separated by ``;``, each ``fixed`` or ``PROCESS=FACTOR:PHI`` changes by ``,``."""
    worlds = []
    for world in (part.strip() for part in text.split(";")):
        if not world:
            continue
        worlds.append([] if world == "fixed" else _parse_changes(world))
    if not worlds:
        raise ConfigError("--worlds: no world given")
    return worlds


def _parse_changes(world: str) -> list[Change]:
    changes: list[Change] = []
    for item in (part.strip() for part in world.split(",")):
        name, sep, value = item.partition("=")
        factor, colon, phi = value.partition(":")
        if not sep or not colon:
            raise ConfigError(f"--worlds: {item!r} is not PROCESS=FACTOR:PHI")
        if name not in PROCESSES:
            raise ConfigError(f"--worlds: unknown process {name!r}; known: {list(PROCESSES)}")
        if name in (change[0] for change in changes):
            raise ConfigError(f"--worlds: {name!r} is changed twice in {world!r}")
        try:
            changes.append((name, float(factor), float(phi)))
        except ValueError as error:
            raise ConfigError(f"--worlds: {item!r} is not PROCESS=FACTOR:PHI ({error})") from None
    return changes


def world_name(changes: list[Change]) -> str:
    """A world's folder name: ``fixed``, or ``<process>_std<factor>_phi<phi>`` joined by ``+``."""
    if not changes:
        return "fixed"
    return "+".join(f"{name}_std{factor:g}_phi{phi:g}" for name, factor, phi in changes)


def changed_world(base: EnvConfig, changes: list[Change]) -> EnvConfig:
    """``base`` with only the named processes changed (:func:`scaled_process`)."""
    processes = base.processes
    for name, factor, phi in changes:
        processes = replace(
            processes, **{name: scaled_process(getattr(processes, name), factor, phi)}
        )
    return replace(base, processes=processes)


def world_rows(
    name: str,
    world: EnvConfig,
    episodes: pd.DataFrame,
    controllers: list[str],
    targets: TargetConfig,
    chance: ChanceConfig,
) -> list[dict[str, float | int | str]]:
    """One row per controller of one world: its processes, the counts and the chances.

    ``episodes`` is the world's ``ar1_episodes`` table (the IDM's among them). The stream's
    and the leader's speed's std (m/s) and swing over 300 s (m/s) and the depth's std (m)
    say what the world is.
    """
    base = episodes[episodes["controller"] == IDM_NAME].sort_values("episode")
    baseline = episode_failures(base, targets)  # once: every policy's reward is against it
    processes = world.processes
    rows: list[dict[str, float | int | str]] = []
    for controller in controllers:
        own = episodes[episodes["controller"] == controller].sort_values("episode")
        is_idm = controller == IDM_NAME
        table = chance_table(
            episode_failures(own, targets),
            None if is_idm else baseline,
            replace(targets, controller=controller, baseline="none" if is_idm else IDM_NAME),
            chance,
            baseline_rows=False,
        )
        table = table[table["controller"] == controller].set_index("target")
        row: dict[str, float | int | str] = {
            "world": name,
            "stream_std_ms": processes.stream.std,
            "stream_swing_300s_ms": swing_std(processes.stream, world.dt_s),
            "leader_speed_std_ms": processes.leader_speed.std,
            "leader_speed_swing_300s_ms": swing_std(processes.leader_speed, world.dt_s),
            "depth_below_keel_std_m": processes.depth_below_keel.std,
            "depth_below_keel_phi": processes.depth_below_keel.phi,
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
    parser.add_argument("--worlds", default="fixed", help="see the module's docstring")
    parser.add_argument("--episodes", type=int, default=6000)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--draws", type=int, default=ChanceConfig.draws)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    targets = TargetConfig()
    chance = ChanceConfig(draws=args.draws)
    fixed = validation_world(RewardConfig())
    try:  # every world checked before the first runs
        parsed = parse_worlds(args.worlds)
        worlds = {world_name(changes): changed_world(fixed, changes) for changes in parsed}
    except ConfigError as error:
        raise SystemExit(str(error)) from None
    if len(worlds) < len(parsed):
        raise SystemExit(f"--worlds: a world is given twice: {list(worlds)}")
    drawn = targets.ar1_batches * targets.ar1_batch_episodes
    if args.episodes < drawn:
        raise SystemExit(f"--episodes {args.episodes}: the chance needs one set, {drawn} or more")
    profile = load_profile(DEFAULT_PROFILE)
    controllers = _controllers(args.policy, fixed)
    names = [c.name for c in controllers]
    if len(set(names)) < len(names):
        raise SystemExit(f"two controllers share a name (policy folders alike?): {names}")
    rows = []
    for name, world in worlds.items():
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
