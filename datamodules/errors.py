"""Errors and warnings raised by the data layer.

Exceptions are built from one message string, so a DataLoader worker's error is re-raised in
the main process with the same type and a message that names the offending file.
"""

from pathlib import Path


class DatasetFormatError(ValueError):
    """A dataset file does not follow its format; the message names the file (and line)."""


class DataConfigError(ValueError):
    """Data options that are impossible or contradict the files found; the message names the option."""


class FrameReadError(OSError):
    """An image or depth file could not be read or decoded; the message names the file."""


class DataWarning(UserWarning):
    """Part of a dataset was skipped (missing frames, invalid poses, unknown pairs)."""


# The data layer's errors, each with a message naming the file or option: train.py and eval.py print
# them as one line instead of a traceback (FileNotFoundError: a missing root or split file).
DATA_ERRORS = (DataConfigError, DatasetFormatError, FrameReadError, FileNotFoundError)


def read_text(path: str | Path) -> str:
    """The text of ``path``; ``DatasetFormatError`` naming it when it is not UTF-8 text."""
    try:
        return Path(path).read_text()
    except UnicodeDecodeError:
        raise format_error(path, None, "not a UTF-8 text file") from None


def format_error(path: str | Path, line: int | None, problem: str) -> DatasetFormatError:
    """``DatasetFormatError("<path>:<line>: <problem>")`` (line omitted when None)."""
    where = f"{path}:{line}" if line is not None else str(path)
    return DatasetFormatError(f"{where}: {problem}")
