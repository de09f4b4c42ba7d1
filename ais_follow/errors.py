"""Exceptions raised for bad user input.

Every error names the file and, where it applies, the line or row and the field, so that a
user can find the problem without reading a traceback.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


class AisFollowError(Exception):
    """Base class of the errors that the command line reports as a clear message."""


class AisFollowWarning(UserWarning):
    """Input that is used, but not as its author may have meant (the command line shows it)."""


class InputError(AisFollowError):
    """A user-supplied file cannot be read as asked.

    Parameters
    ----------
    path
        The offending file.
    problem
        What is wrong, in words.
    line
        1-based line (text formats) or row (tabular formats) where the problem is, if known.
    field
        The column or field concerned, if any.
    """

    def __init__(
        self,
        path: str | Path,
        problem: str,
        *,
        line: int | None = None,
        field: str | None = None,
    ) -> None:
        self.path = str(path)
        self.problem = problem
        self.line = line
        self.field = field
        where = self.path
        if line is not None:
            where += f", line {line}"
        if field is not None:
            where += f", field {field!r}"
        super().__init__(f"{where}: {problem}")

    def __reduce__(self) -> tuple:
        """Pickle by keyword arguments, so the error survives the trip from a Dask worker."""
        return (_rebuild_input_error, (self.path, self.problem, self.line, self.field))


def _rebuild_input_error(
    path: str, problem: str, line: int | None, field: str | None
) -> InputError:
    return InputError(path, problem, line=line, field=field)


class ConfigError(AisFollowError):
    """A configuration value or file is invalid."""


@contextmanager
def named_config_errors(path: str | Path, doing: str) -> Iterator[None]:
    """Turn any failure but our own errors into a :class:`ConfigError` naming ``path``.

    For reading files whose libraries (torch, safetensors, numpy, json, zip) raise many kinds
    of exception on tampered or truncated content.

    Parameters
    ----------
    path
        The file or folder being read.
    doing
        What failed, for the message (e.g. ``"checkpoint cannot be restored"``).
    """
    try:
        yield
    except AisFollowError:
        raise
    except Exception as exc:
        raise ConfigError(f"{path}: {doing} ({type(exc).__name__}: {exc})") from exc
