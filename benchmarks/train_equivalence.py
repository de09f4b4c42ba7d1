"""SB3 against JAX training, as distributions over seeds (issue 15's equivalence check).

Usage::

    .venv/bin/python benchmarks/train_equivalence.py [--seeds 16] [--steps 40000]
        [--eval-every 5000] [--out runs/equivalence] [--backends sb3,jax] [--compare-only]

Trains ``--seeds`` seeds of the study's config (``paper``) and of the shipped one
(``safe_tgap``) on both backends (SB3: one process per core; JAX: one program per core), all
evaluated on the same held-back episodes, then prints, per evaluation step, each backend's
median and interquartile range of the mean return and of collisions + groundings, whether
each median lies inside the other's IQR, and a two-sided Mann-Whitney U p-value; and draws
``<out>/train_backends.png``. ``--compare-only`` skips the training (reuses ``--out``);
``--backends`` trains only those (the others' runs must already be in ``--out``).
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import replace
from pathlib import Path

import numpy as np

CONFIGS = ("paper", "safe_tgap")
BACKENDS = ("sb3", "jax")


def train_all(
    out: Path, seeds: int, steps: int, eval_every: int, backends: tuple[str, ...] = BACKENDS
) -> None:
    """Train every config on ``backends`` into ``out/<backend>/<config>/seed_<k>``."""
    from ais_follow.resources import config_file
    from ais_follow.rl.config import load_train_config
    from ais_follow.rl.job import train

    for name in CONFIGS:
        config = load_train_config(config_file(name))
        run = replace(config.run, total_steps=steps, eval_every=eval_every, checkpoint_every=steps)
        config = replace(config, run=run)
        for backend in backends:
            train(config, out / backend / name, list(range(seeds)), backend=backend)


def load(out: Path, backend: str, name: str) -> tuple[list[int], np.ndarray, np.ndarray]:
    """Steps, returns ``(seeds, evaluations)`` and collisions + groundings of one set of runs."""
    runs = sorted((out / backend / name).glob("seed_*"))
    rows = [list(csv.DictReader((r / "progress.csv").open())) for r in runs]
    steps = [int(r["step"]) for r in rows[0]]
    returns = np.array([[float(x["mean_return"]) for x in r] for r in rows])
    unsafe = np.array([[int(x["collisions"]) + int(x["groundings"]) for x in r] for r in rows])
    return steps, returns, unsafe


def passes(a: list[np.ndarray], b: list[np.ndarray]) -> np.ndarray:
    """Per evaluation step: does each set's median lie inside the other's IQR, for every measure?

    ``a`` and ``b`` hold one ``(runs, steps)`` array per measure.
    """
    ok = np.ones(a[0].shape[1], dtype=bool)
    for x, y in zip(a, b, strict=True):
        qx, qy = np.percentile(x, [25, 50, 75], axis=0), np.percentile(y, [25, 50, 75], axis=0)
        ok &= (qx[0] <= qy[1]) & (qy[1] <= qx[2]) & (qy[0] <= qx[1]) & (qx[1] <= qy[2])
    return ok


def permuted_passes(runs: dict[str, tuple[list[np.ndarray], int]], permutations: int) -> np.ndarray:
    """Passing steps over all configs when the runs' backend labels are shuffled.

    What the criterion gives two sets of runs from one distribution: each config's runs
    (``(measures, SB3 run count)``, SB3's runs first) are relabelled at random, whole runs at
    a time (a run's evaluation steps are correlated).
    """
    rng = np.random.default_rng(0)
    counts = np.zeros(permutations, dtype=int)
    for measures, first in runs.values():
        for r in range(permutations):
            order = rng.permutation(measures[0].shape[0])
            a = [m[order[:first]] for m in measures]
            b = [m[order[first:]] for m in measures]
            counts[r] += int(passes(a, b).sum())
    return counts


def compare(out: Path, permutations: int = 2000) -> None:
    """Print the table, calibrate the criterion by permutation and draw the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.stats import mannwhitneyu

    fig, axes = plt.subplots(2, 2, figsize=(10, 6), dpi=110, sharex=True)
    passed = total = 0
    runs: dict[str, tuple[list[np.ndarray], int]] = {}
    for col, name in enumerate(CONFIGS):
        data = {b: load(out, b, name) for b in BACKENDS}
        steps = data["sb3"][0]
        print(f"\n**{name}** ({len(data['sb3'][1])} SB3 seeds, {len(data['jax'][1])} JAX seeds)\n")
        print(
            "| step | SB3 return | JAX return | p | SB3 unsafe | JAX unsafe | p | medians "
            "inside the other's IQR |"
        )
        print("| --- | --- | --- | --- | --- | --- | --- | --- |")
        inside_at = passes(data["sb3"][1:], data["jax"][1:])
        for i, step in enumerate(steps):
            cells = []
            for k in (1, 2):
                q = {b: np.percentile(data[b][k][:, i], [25, 50, 75]) for b in BACKENDS}
                for b in BACKENDS:
                    cells.append(f"{q[b][1]:.3g} [{q[b][0]:.3g}, {q[b][2]:.3g}]")
                p = mannwhitneyu(data["sb3"][k][:, i], data["jax"][k][:, i]).pvalue
                cells.append(f"{p:.2f}")
            inside = bool(inside_at[i])
            passed += inside
            total += 1
            print(f"| {step} | " + " | ".join(cells) + f" | {'yes' if inside else 'no'} |")
        runs[name] = (
            [np.concatenate([data["sb3"][k], data["jax"][k]]) for k in (1, 2)],
            len(data["sb3"][1]),
        )
        for row, k, label in ((0, 1, "mean return"), (1, 2, "collisions + groundings")):
            ax = axes[row][col]
            for b, color in (("sb3", "C0"), ("jax", "C1")):
                q = np.percentile(data[b][k], [25, 50, 75], axis=0)
                ax.plot(steps, q[1], "o-", color=color, label=f"{b} median")
                ax.fill_between(steps, q[0], q[2], color=color, alpha=0.25, label=f"{b} IQR")
            ax.set_ylabel(label)
            if row == 0:
                ax.set_title(name)
            else:
                ax.set_xlabel("training steps")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "train_backends.png")
    print(f"\nmedians inside the other's IQR at {passed} of {total} evaluation steps")
    null = permuted_passes(runs, permutations)
    print(
        f"the same count with the runs' backend labels shuffled ({permutations} permutations, "
        f"runs kept whole): median {np.median(null):.0f}, IQR [{np.percentile(null, 25):.0f}, "
        f"{np.percentile(null, 75):.0f}]; at most {passed} in {np.mean(null <= passed):.0%}"
    )


def main() -> None:
    """Train (unless --compare-only) and compare."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=16)
    parser.add_argument("--steps", type=int, default=40_000)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--out", type=Path, default=Path("runs/equivalence"))
    parser.add_argument("--backends", default=",".join(BACKENDS))
    parser.add_argument("--compare-only", action="store_true")
    parser.add_argument("--permutations", type=int, default=2000)
    args = parser.parse_args()
    backends = tuple(b for b in args.backends.split(",") if b)
    if unknown := set(backends) - set(BACKENDS):
        parser.error(f"--backends: unknown {sorted(unknown)}; choose from {list(BACKENDS)}")
    if not args.compare_only:
        train_all(args.out, args.seeds, args.steps, args.eval_every, backends)
    compare(args.out, args.permutations)


if __name__ == "__main__":
    main()
