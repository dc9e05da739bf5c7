"""Atomic writes: a file (or a batch of files) appears complete under its name, or not at all.

Every result file goes to a temporary name in its own directory and is renamed into
place, so a job killed at any point leaves complete files or none. The temporary
file is created with mode 0o666 and the process's umask applied by the kernel (as
``open`` would), so results get the permissions the user's umask gives
(``tempfile.mkstemp`` would make them 0o600).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "staged_files"]

_TRIES = 100  # temporary names tried before giving up (each is 32 random bits)


def _create_temporary(path: Path) -> tuple:
    """A new, exclusive temporary file next to ``path``: (its path, an fd open for writing)."""
    for _ in range(_TRIES):
        tmp = path.with_name(f".{path.name}.{os.urandom(4).hex()}.tmp")
        try:
            return tmp, os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
    raise FileExistsError(f"{path}: no free temporary name after {_TRIES} tries")


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and an atomic rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp, fd = _create_temporary(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:  # SIGTERM/SIGINT included: no temporary is left behind
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path, text: str) -> Path:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    return atomic_write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def staged_files(outdir):
    """A temporary folder inside ``outdir`` whose files are renamed into ``outdir`` at the end.

    For writers that open their own files (matplotlib's ``savefig``): each file they
    write appears in ``outdir`` complete, by a rename. If the block raises, nothing
    is moved and the folder is removed.
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=outdir, prefix=".staged.", suffix=".tmp"))
    try:
        yield stage
        for f in sorted(stage.iterdir()):
            os.replace(f, outdir / f.name)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
