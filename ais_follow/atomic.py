"""Atomic writes: results appear complete or not at all, one file or a set of them.

Every result file is written to a temporary name in the destination folder and renamed into
place when complete, so that an interrupted or failed run never leaves a partial file
(:func:`atomic_path`). A command's several outputs are committed together under a journal
(:func:`output_set`), and :func:`recover` finishes or cleans what a killed run left.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from ais_follow.errors import InputError


@contextlib.contextmanager
def atomic_path(destination: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``destination``; rename it into place on success.

    Parameters
    ----------
    destination
        Final path of the file. Its folder is created if missing.

    Yields
    ------
    Path
        A fresh temporary path in the same folder (same file system, so the rename is atomic).
        If the body raises, the temporary file is removed and ``destination`` is untouched.
    """
    destination = Path(destination)
    tmp_path = _temporary_beside(destination)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; results are for reading
        os.replace(tmp_path, destination)
    except OSError as exc:
        tmp_path.unlink(missing_ok=True)
        if _is_write_failure(exc, tmp_path):
            raise InputError(destination, f"cannot write: {exc.strerror or exc}") from exc
        raise
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def _temporary_beside(destination: Path) -> Path:
    """A fresh empty temporary file in ``destination``'s folder (created), named for recovery.

    Raises
    ------
    InputError
        If ``destination`` is a folder or its folder cannot be written.
    """
    if destination.is_dir():
        raise InputError(destination, "is a folder; give the path of a file to write")
    try:
        destination.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(
            prefix=f".{destination.name}{TEMP_MARK}{os.getpid()}.", dir=destination.parent
        )
    except OSError as exc:
        raise InputError(destination, f"cannot write: {exc.strerror or exc}") from exc
    os.close(fd)
    return Path(name)


WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EFBIG})
"""Errors that mean the destination cannot take the file (full, read-only, too big); a
permission error counts only when it names the temporary (it may be an input's)."""


def _is_write_failure(exc: OSError, tmp_path: Path) -> bool:
    """Whether ``exc`` came from writing the result, not from reading an input."""
    if exc.errno in WRITE_ERRNOS or exc.filename in (str(tmp_path), tmp_path):
        return True
    text = str(exc)
    return str(tmp_path) in text or "No space left" in text or "Read-only file system" in text


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(destination: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``destination`` atomically."""
    with atomic_path(destination) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json_atomic(destination: str | Path, payload: Any) -> None:
    """Write ``payload`` as indented JSON to ``destination`` atomically."""
    write_text_atomic(destination, json_text(payload))


def json_text(payload: Any) -> str:
    """``payload`` as the indented JSON every report is written in."""
    return json.dumps(payload, indent=2, sort_keys=False) + "\n"


def write_json(path: str | Path, payload: Any) -> None:
    """Write ``payload`` as indented JSON to ``path`` (a staged path: not atomic itself)."""
    Path(path).write_text(json_text(payload), encoding="utf-8")


def scratch_folder(parent: str | Path, purpose: str) -> Path:
    """A fresh scratch folder in ``parent`` that :func:`recover` removes if its run dies."""
    return Path(tempfile.mkdtemp(prefix=f".{purpose}{TEMP_MARK}{os.getpid()}.", dir=parent))


JOURNAL_PREFIX = ".aisfollow-journal."
"""Name start of a commit journal (``<prefix><pid>.<random>.json``) beside the outputs."""
TEMP_MARK = ".aisfollow-tmp."
"""Part of every temporary name of a staged output (``.<name>.aisfollow-tmp.<pid>.<random>``)."""


class OutputSet:
    """Outputs of one command, written to temporaries and committed together.

    :meth:`stage` gives a temporary path beside each destination; :meth:`commit` writes a
    journal listing every (temporary, destination) pair, renames them all, then deletes the
    journal. A kill at any point leaves either the old files with stale temporaries (no
    journal: :func:`recover` deletes them) or a journal whose renames :func:`recover` rolls
    forward (every temporary was complete before the journal was written), so the next run of
    any command sees all old or all new outputs, never a mix.
    """

    def __init__(self) -> None:
        self.pairs: list[tuple[Path, Path]] = []

    def stage(self, destination: str | Path) -> Path:
        """A fresh temporary path for ``destination`` (its folder created)."""
        destination = Path(destination)
        if any(dest == destination for _, dest in self.pairs):
            raise InputError(destination, "is written twice by this command")
        tmp = _temporary_beside(destination)
        self.pairs.append((tmp, destination))
        return tmp

    def commit(self) -> None:
        """Rename every staged file into place, all or none (see the class docstring)."""
        if not self.pairs:
            return
        for tmp, _ in self.pairs:
            os.chmod(tmp, 0o666 & ~_umask())
        if len(self.pairs) == 1:  # one rename is atomic by itself
            os.replace(*self.pairs[0])
            return
        folder = self.pairs[0][1].parent
        journal = folder / f"{JOURNAL_PREFIX}{os.getpid()}.{uuid.uuid4().hex}.json"
        staged = journal.with_name(journal.name + ".tmp")
        body = [[str(t.resolve()), str(d.resolve())] for t, d in self.pairs]
        staged.write_text(json.dumps({"renames": body}), encoding="utf-8")
        _fsync(staged)
        os.replace(staged, journal)  # the commit point
        for tmp, destination in self.pairs:
            os.replace(tmp, destination)
        journal.unlink()

    def discard(self) -> None:
        """Delete every staged temporary (the destinations are untouched)."""
        for tmp, _ in self.pairs:
            tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def output_set() -> Iterator[OutputSet]:
    """Stage outputs in the body; commit them together if it succeeds, else discard them.

    Examples
    --------
    >>> with output_set() as outputs:  # doctest: +SKIP
    ...     table.to_parquet(outputs.stage("tracks.parquet"))
    ...     outputs.stage("cleaning.json").write_text(report)
    """
    outputs = OutputSet()
    try:
        yield outputs
        outputs.commit()
    except OSError as exc:
        outputs.discard()
        tmp = next((t for t, _ in outputs.pairs if _is_write_failure(exc, t)), None)
        if tmp is not None:
            destination = dict(outputs.pairs)[tmp]
            raise InputError(destination, f"cannot write: {exc.strerror or exc}") from exc
        raise
    except BaseException:
        outputs.discard()
        raise


def _fsync(path: Path) -> None:
    with path.open("rb") as handle:
        os.fsync(handle.fileno())


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _owner_pid(name: str, mark: str) -> int | None:
    """The process id written into a temporary or journal name after ``mark``."""
    try:
        return int(name.split(mark, 1)[1].split(".", 1)[0])
    except (IndexError, ValueError):
        return None


def recover(folders: Iterable[str | Path]) -> list[str]:
    """Finish or clean up what a killed command left in ``folders``.

    A journal is rolled forward (its remaining renames done, then it is deleted); temporaries
    of staged outputs and journals being written, whose process is gone, are deleted. Files
    of a command still running (its process alive) are left alone.

    Parameters
    ----------
    folders
        Folders of a command's inputs and outputs.

    Returns
    -------
    list of str
        What was done, one line per file (for a note to the user).
    """
    done: list[str] = []
    for folder in {Path(f).resolve() for f in folders}:
        if not folder.is_dir():
            continue
        for journal in sorted(folder.glob(f"{JOURNAL_PREFIX}*.json")):
            pid = _owner_pid(journal.name, JOURNAL_PREFIX)
            if pid is not None and pid != os.getpid() and _alive(pid):
                continue
            try:
                renames = json.loads(journal.read_text(encoding="utf-8"))["renames"]
            except (OSError, ValueError, KeyError, TypeError):
                continue  # not ours or unreadable: leave it for a person to look at
            for tmp, destination in renames:
                if Path(tmp).exists():
                    os.replace(tmp, destination)
                    done.append(f"completed the interrupted write of {destination}")
            journal.unlink(missing_ok=True)
        for leftover in [*folder.glob(f".*{TEMP_MARK}*"), *folder.glob(f"{JOURNAL_PREFIX}*.tmp")]:
            mark = TEMP_MARK if TEMP_MARK in leftover.name else JOURNAL_PREFIX
            pid = _owner_pid(leftover.name, mark)
            if pid is None or pid == os.getpid() or _alive(pid):
                continue
            if leftover.is_dir():
                shutil.rmtree(leftover, ignore_errors=True)
            else:
                leftover.unlink(missing_ok=True)
            done.append(f"removed {leftover.name}, left by an interrupted run")
    return done
