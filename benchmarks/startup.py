"""Startup of the command line: ``aisfollow --help`` as whole processes, against bare Python.

Reports the median wall time of ``python -m aisfollow_cli.main --help`` (the installed
``aisfollow`` script runs the same), and of ``aisfollow extract --help``, each as a ratio to
``python -c pass`` and to ``python -c "import typer"`` timed in the same run. Goal: 0.3 s for
``--help``.

    python benchmarks/startup.py --repeats 15
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time


def _median_s(command: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    repeats = parser.parse_args().repeats
    python = [sys.executable]
    bare = _median_s([*python, "-c", "pass"], repeats)
    typer_only = _median_s([*python, "-c", "import typer"], repeats)
    rows = {
        "aisfollow --help": _median_s([*python, "-m", "aisfollow_cli.main", "--help"], repeats),
        "aisfollow extract --help": _median_s(
            [*python, "-m", "aisfollow_cli.main", "extract", "--help"], repeats
        ),
    }
    print(f"baselines: python -c pass {bare:.3f} s; import typer {typer_only:.3f} s")
    for name, seconds in rows.items():
        print(
            f"{name:26s} {seconds:.3f} s  = {seconds / bare:.1f}x bare python, "
            f"{seconds / typer_only:.1f}x import typer (goal 0.3 s)"
        )


if __name__ == "__main__":
    main()
