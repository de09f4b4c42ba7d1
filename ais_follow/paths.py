"""Checks on where a command writes, made before any work: no output may replace an input.

Outputs that resolve (symlinks followed) to an input, to each other, or, for an output
folder replaced whole, to a folder holding an input, are refused with an
:class:`~ais_follow.errors.InputError` naming both, so that ``ingest x.nmea --out x.nmea``
cannot turn a raw recording into Parquet. Before the check, what a killed run left in
these folders is finished or cleaned (:func:`ais_follow.atomic.recover`), with a warning.
"""

from __future__ import annotations

import tempfile
import warnings
from collections.abc import Iterable, Mapping
from pathlib import Path

from ais_follow.atomic import recover
from ais_follow.errors import AisFollowWarning, InputError


def _resolved(path: str | Path) -> Path:
    return Path(path).expanduser().resolve()


def check_outputs(
    inputs: Iterable[str | Path],
    outputs: Mapping[str, str | Path | None],
    folders: Iterable[str] = (),
) -> None:
    """Refuse outputs that would overwrite an input or another output.

    Parameters
    ----------
    inputs
        Files (or folders) the command reads.
    outputs
        Outputs by option name (e.g. ``{"--out": ..., "--report": ...}``); ``None``: not
        written.
    folders
        Names in ``outputs`` that are folders replaced whole: no input may lie inside them.

    Raises
    ------
    InputError
        Naming the output, its option and what it would overwrite.
    """
    inputs = list(inputs)
    folders_touched = [Path(p).parent for p in inputs]
    folders_touched += [Path(p).parent for p in outputs.values() if p is not None]
    for line in recover([*folders_touched, tempfile.gettempdir()]):
        warnings.warn(AisFollowWarning(line), stacklevel=2)
    read = {_resolved(p): Path(p) for p in inputs}
    seen: dict[Path, str] = {}
    folder_names = set(folders)
    for option, path in outputs.items():
        if path is None:
            continue
        target = _resolved(path)
        if target in read:
            raise InputError(path, f"{option} would overwrite the input {read[target]}")
        if target in seen:
            raise InputError(path, f"{option} and {seen[target]} name the same file")
        if option in folder_names:
            inside = next((p for r, p in read.items() if target in r.parents), None)
            if inside is not None:
                raise InputError(
                    path, f"{option} is a folder replaced whole, and it holds the input {inside}"
                )
        seen[target] = option
