"""Files that are never seen half-written: written to a temporary file next to the target, then
renamed over it (a rename within one folder is atomic on POSIX file systems)."""

import contextlib
import os
import secrets
from pathlib import Path
from typing import BinaryIO, Iterator


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[BinaryIO]:
    """A binary file to write ``path``'s new content into: flushed to disk and renamed over
    ``path`` when the block ends, removed if it raises (readers see the old file or the new one)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(8)}.tmp")
    # O_EXCL: a new file of our own; mode 0666 less the umask, the permissions a plain write gives
    # (tempfile.mkstemp's are always 0600)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: str | Path, data: bytes | str) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` through ``atomic_file``."""
    with atomic_file(path) as f:
        f.write(data.encode() if isinstance(data, str) else data)
