"""Reproduce docs/validate.md's comparison table (issue 16).

Validates in the fixed world, each over the five scenarios, ``--variants 50`` and AR(1)
batches of 500 episodes at three seeds:

- the shipped ``models/ddpg_paper`` and the IDM, each with and without ``--safety-filter``;
- the study's config (``configs/paper_study.toml``), trained here with ``--backend jax`` on
  eight seeds, each seed's policy validated alone; the table gives the interquartile mean
  across seeds and a bootstrap 95 % interval of it (rliable style).

Usage (from the repository root, after ``make install``)::

    .venv/bin/python experiments/validation_table.py --out runs/validation_table [--jobs 2]

Report folders land under ``--out``; the markdown table is printed and written to
``--out/table.md``. Steps that already have their output are not run again.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

AISFOLLOW = [sys.executable, "-m", "ais_follow"]
AR1_SEEDS = (2_000_000, 2_000_001, 2_000_002)
STUDY_SEEDS = tuple(range(8))
SCENARIOS = ("sine", "rhine", "platoon", "replay")
VARIANTS = ("sine", "rhine", "platoon")


def run(command: list[str], done: Path) -> None:
    """Run a CLI command unless ``done`` exists."""
    if done.exists():
        return
    subprocess.run([*AISFOLLOW, *command, "--quiet"], check=True)


def validate_all(policy: list[str], out: Path, extra: list[str]) -> list[Path]:
    """The first seed with every scenario and the variants, the others AR(1) only."""
    folders = [out / f"seed_{seed}" for seed in AR1_SEEDS]
    for k, (seed, folder) in enumerate(zip(AR1_SEEDS, folders, strict=True)):
        scope = ["--variants", "50"] if k == 0 else ["--scenarios", "ar1"]
        command = ["validate", *policy, *scope, "--seed", str(seed), "--out", str(folder)]
        run([*command, *extra], folder / "summary.md")
    return folders


def figures(folders: list[Path]) -> pd.DataFrame:
    """One row per controller of a policy's reports: the table's columns."""
    ar1 = pd.concat([pd.read_csv(f / "metrics.csv").query("scenario == 'ar1'") for f in folders])
    first = pd.read_csv(folders[0] / "metrics.csv")
    variants = pd.read_csv(folders[0] / "variant_summary.csv")
    rows = []
    for controller, block in ar1.groupby("controller", sort=False):
        row: dict[str, float | str] = {"controller": controller}
        row["ar1_collisions"] = float(block["collided"].sum())
        row["ar1_groundings"] = float(block["grounded"].sum())
        row["ar1_min_gap_m"] = float(block["min_gap_m"].min())
        row["ar1_study_return"] = float(block["mean_study_reward"].mean() * 500)
        own = first[first["controller"] == controller]
        for scenario in SCENARIOS:
            case = own[own["scenario"] == scenario]
            if case.empty:
                continue
            row[f"{scenario}_collided"] = float(case["collided"].max())
            row[f"{scenario}_min_gap_m"] = float(case["min_gap_m"].min())
        platoon = own[own["scenario"] == "platoon"]
        if not platoon.empty:
            row["platoon_max_ratio"] = float(
                platoon[["string_stability_ratio", "string_stability_ptp_ratio"]].max().max()
            )
        mine = variants[variants["controller"] == controller]
        for scenario in VARIANTS:
            v = mine[mine["scenario"] == scenario]
            if v.empty:
                continue
            row[f"var_{scenario}_collided"] = float(v["collided"].iloc[0])
            row[f"var_{scenario}_min_gap_m"] = float(v["min_gap_m"].iloc[0])
            if scenario == "platoon":
                row["var_platoon_string_stable_share"] = float(v["string_stable_share"].iloc[0])
                row["var_platoon_max_ratio"] = float(
                    v[["max_string_stability_ratio", "max_string_stability_ptp_ratio"]]
                    .max(axis=1)
                    .iloc[0]
                )
        rows.append(row)
    return pd.DataFrame(rows)


def iqm_interval(values: np.ndarray, seed: int = 0) -> tuple[float, float, float]:
    """Interquartile mean and a percentile-bootstrap 95 % interval of it."""
    values = np.asarray(values, float)
    iqm = float(stats.trim_mean(values, 0.25))
    if np.ptp(values) == 0:
        return iqm, iqm, iqm
    result = stats.bootstrap(
        (values,),
        lambda v, axis: stats.trim_mean(v, 0.25, axis=axis),
        n_resamples=2000,
        method="percentile",
        random_state=np.random.default_rng(seed),
    )
    return iqm, float(result.confidence_interval.low), float(result.confidence_interval.high)


def main() -> None:
    """Run every report that is missing, then print and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/validation_table"))
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    out: Path = args.out
    study = out / "paper_study"
    seeds = ",".join(map(str, STUDY_SEEDS))
    train = ["train", "--config", "paper_study", "--backend", "jax", "--seeds", seeds]
    run([*train, "--out", str(study)], study / "summary.csv")
    tasks = [([], out / "shipped", ["--safety-filter"])]
    tasks += [
        (["--policy", str(study / f"seed_{s}")], out / f"study_seed_{s}", ["--controllers", "rl"])
        for s in STUDY_SEEDS
    ]
    with ThreadPoolExecutor(args.jobs) as pool:
        reports = list(pool.map(lambda t: validate_all(*t), tasks))
    shipped = figures(reports[0])
    shipped["controller"] = shipped["controller"].replace(
        {"rl": "shipped", "rl+filter": "shipped+filter"}
    )
    per_seed = pd.concat([figures(r) for r in reports[1:]], ignore_index=True)
    columns = [c for c in per_seed.columns if c != "controller"]
    study_row: dict[str, str] = {
        "controller": f"paper_study ({len(STUDY_SEEDS)} seeds, IQM [95 % CI])"
    }
    for column in columns:
        iqm, low, high = iqm_interval(per_seed[column].to_numpy())
        study_row[column] = f"{iqm:.3g} [{low:.3g}, {high:.3g}]"
    table = pd.concat([shipped.astype(object), pd.DataFrame([study_row])], ignore_index=True)
    per_seed.to_csv(out / "paper_study_per_seed.csv", index=False)
    table.to_csv(out / "table.csv", index=False)
    text = _markdown(table)
    (out / "table.md").write_text(text)
    print(text)


def _markdown(table: pd.DataFrame) -> str:
    """The table transposed (metrics as rows, controllers as columns)."""
    names = list(table["controller"])
    lines = ["| metric | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for column in table.columns[1:]:
        cells = []
        for value in table[column]:
            if isinstance(value, float):
                cells.append(f"{value:.3g}" if np.isfinite(value) else "n/a")
            else:
                cells.append(str(value))
        lines.append(f"| {column} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
