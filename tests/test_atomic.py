"""engine.atomic.atomic_open: regular files are replaced whole; links, devices and pipes stay what they are."""

from __future__ import annotations

import os
import stat
import threading

import pytest

from engine.atomic import atomic_open


def test_a_new_file_appears_whole_with_the_usual_mode(tmp_path):
    target = tmp_path / "out.csv"
    with atomic_open(target) as fh:
        fh.write("a,b\n")
        assert not target.exists()  # nothing at the target until the write has finished
    assert target.read_text() == "a,b\n"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    assert [p.name for p in tmp_path.iterdir()] == ["out.csv"]


def test_a_replaced_file_keeps_its_mode_and_a_failed_write_keeps_the_old_text(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("old")
    target.chmod(0o640)
    with atomic_open(target) as fh:
        fh.write("new")
    assert target.read_text() == "new" and stat.S_IMODE(target.stat().st_mode) == 0o640
    with pytest.raises(RuntimeError), atomic_open(target) as fh:
        fh.write("half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "new" and [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_a_symbolic_link_is_followed_and_stays_a_link(tmp_path):
    real = tmp_path / "real.svg"
    real.write_text("old")
    link = tmp_path / "link.svg"
    link.symlink_to(real)
    with atomic_open(link) as fh:
        fh.write("new")
    assert link.is_symlink() and real.read_text() == "new"


def test_a_named_pipe_is_written_in_place_not_replaced(tmp_path):
    """Renaming over a pipe (or a device such as /dev/null) would put a regular file in its
    place; the writer opens it instead, and a reader on the other end gets the text."""
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()), daemon=True)
    reader.start()
    with atomic_open(fifo) as fh:
        fh.write("through the pipe\n")
    reader.join(timeout=10)
    assert got == ["through the pipe\n"]
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert [p.name for p in tmp_path.iterdir()] == ["pipe"]
