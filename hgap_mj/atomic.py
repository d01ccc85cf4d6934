"""Atomic file writes: the one helper behind every checkpoint, recording, plot and JSON the project writes.

A file is written to a temporary ``.<name>.<random>.tmp`` in its own folder, fsynced, given the user's
normal file mode, and renamed over the final name with ``os.replace``. A crash or Ctrl-C mid-write
leaves the previous file intact and never a truncated one under the final name; leftovers of such
crashes are removed by the next write of the same file (``remove_stale``).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

TMP_SUFFIX = ".tmp"


def default_file_mode() -> int:
    """``0o666`` less the process umask: the mode ``open()`` would give a new file (0644 under umask 022)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def remove_stale(path: str | Path) -> list[Path]:
    """Removes temporary files that crashed writes of ``path`` left behind; returns them."""
    path = Path(path)
    stale = sorted(path.parent.glob(f".{path.name}.*{TMP_SUFFIX}"))
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yields a temporary path next to ``path``; on success it replaces ``path``, on any error it is removed.

    The folder must exist. Usage: ``with atomic_path(out) as tmp: write(tmp)``.
    """
    path = Path(path)
    remove_stale(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.chmod(tmp, default_file_mode())  # mkstemp creates 0600; a checkpoint or recording is meant to be shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Writes ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
