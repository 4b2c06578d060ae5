"""The one exception family sculpt raises on purpose.

Every error a user can cause (a bad file, a bad option, an unwritable folder) is a
:class:`SculptError` whose message is one line naming the file and the problem. The CLI
prints that line in red and exits with :attr:`SculptError.exit_code`; anything else that
escapes is a bug.
"""

from __future__ import annotations


class SculptError(Exception):
    """Base class of every error sculpt raises for a user to read."""

    #: Process exit code the CLI uses for this error.
    exit_code: int = 1


class UsageError(SculptError):
    """An option or argument has a value sculpt cannot use (exit code 2)."""

    exit_code = 2


class InputError(SculptError):
    """An input file is missing, unreadable or not a usable mesh (exit code 3)."""

    exit_code = 3


class OutputError(SculptError):
    """An output cannot be written: unwritable folder, existing file, ... (exit code 3)."""

    exit_code = 3


class PathError(SculptError):
    """The operating system refused a named path: a name too long for the file system, no
    permission, a loop of links (exit code 3)."""

    exit_code = 3


def user_error(exc: BaseException) -> SculptError | None:
    """``exc`` as the one-line error a user reads, where it is one: a :class:`SculptError`
    as it is, an ``OSError`` about a named path (``PATH: File name too long``) as a
    :class:`PathError`; ``None`` for anything else (a bug)."""
    if isinstance(exc, SculptError):
        return exc
    if isinstance(exc, OSError) and exc.filename is not None:
        return PathError(f"{exc.filename}: {exc.strerror or exc}")
    return None
