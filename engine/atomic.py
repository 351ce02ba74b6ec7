"""Atomic file output: write to a temporary file beside the target, then rename over it.

Only a regular file (or a path not there yet) is replaced that way. A symbolic link is
followed: the file it points to is replaced and the link stays. A target that is not a
regular file (a device such as /dev/null, a named pipe) is written in place: renaming over
it would replace the device itself with a file, and there is no half-written file to avoid.
"""

from __future__ import annotations

import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path

_UMASK = os.umask(0o022)  # read once at import (setting it is process-wide), then restored
os.umask(_UMASK)


@contextmanager
def atomic_open(path, mode: str = "w", **kwargs):
    """Open a temporary file next to `path`; on success it replaces `path`, on error vanishes.

    A new file gets the usual mode (0666 less the umask), a replaced one keeps its own; a
    target that exists and is not a regular file is opened and written directly (module doc).
    """
    target = Path(path)
    if target.is_symlink():
        target = target.resolve()
    try:
        st = os.stat(target)
    except FileNotFoundError:
        st = None
    if st is not None and not stat.S_ISREG(st.st_mode):
        with open(target, mode, **kwargs) as fh:
            yield fh
        return
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent or ".")
    try:
        os.fchmod(fd, stat.S_IMODE(st.st_mode) if st is not None else 0o666 & ~_UMASK)  # mkstemp: 0600
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
