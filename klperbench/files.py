"""Files replaced whole or not at all: write a temporary file in the same directory, fsync, rename."""

from __future__ import annotations

import errno
import os
from pathlib import Path

LOW_SPACE = 1 << 20  # bytes free below which a write that reported no error is taken to have failed


def fsync_dir(path: Path) -> None:
    """Make a rename in `path` durable."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_text_atomic(path: str | Path, text: str, durable: bool = False) -> None:
    """Replace `path` with `text`; a reader sees the old file or the new one, never a part.

    durable=True also fsyncs the file and its directory, so the new content survives a power cut
    (checkpoint manifests); without it a crash may leave the old content, never a torn file.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w", newline="") as f:
            f.write(text)
            if durable:
                f.flush()
                os.fsync(f.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)  # a full disk: the old file stays, and no part of the new one
        raise
    os.replace(tmp, path)
    if durable:
        fsync_dir(path.parent)


def is_disk_full(e: BaseException) -> bool:
    """An OSError of a full disk or an exhausted quota."""
    return isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT)


def check_space(path: Path) -> None:
    """OSError(ENOSPC) where the filesystem of `path` has almost no space left: a writer that reports
    nothing (the recording's, which writes from its own thread) has then most likely lost data."""
    st = os.statvfs(path)
    if st.f_bavail * st.f_frsize < LOW_SPACE:
        raise OSError(errno.ENOSPC, f"No space left on device (under {LOW_SPACE >> 20} MiB free)", str(path))
