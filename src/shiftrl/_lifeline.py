"""Child processes that end with the process they work for, however it ends — SIGKILL included.

A process killed by SIGKILL runs no cleanup, so its children must notice on their own. Two ways, used together:

* :func:`set_parent_death_signal` — Linux's ``prctl(PR_SET_PDEATHSIG, SIGKILL)``: the kernel kills this process
  when its parent *thread* exits. Instant and independent of what the process is busy with, but tied to the
  thread that started the process, and only to the direct parent (a pool worker's parent is the fork server).
* :class:`Lifeline` and :func:`exit_with_owner` — a pipe whose write end only the owner holds; a thread in the
  child blocks on the read end and ends the child at end-of-file, which the kernel delivers when the owner's
  end is closed, by :meth:`Lifeline.close` or by the owner's death. Portable, tied to the owner *process*, also
  across a fork server in between.

The servers multiprocessing starts need neither to end eventually: the fork server exits once every holder of
its "alive" pipe (the process that started it and every child it forked) is gone, and the resource tracker once
every holder of its pipe is gone — after unlinking what they leaked, which killing it early would leave behind.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
from multiprocessing.connection import Connection
from types import FrameType
from typing import Any

__all__ = ["Lifeline", "exit_with_owner", "in_fork_server_preload", "set_parent_death_signal"]

_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def set_parent_death_signal() -> bool:
    """Ask the kernel to SIGKILL this process when its parent thread exits; ``False`` where that is unavailable.

    If the parent died before this call, no signal comes; callers pair it with a :class:`Lifeline` (or another
    check) for that window and for other systems.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        result: int = libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # no C library to load, or one without prctl
        return False
    return result == 0


class Lifeline:
    """The owner's side: a pipe whose read end (:attr:`reader`) goes to the children the owner starts.

    Pass :attr:`reader` in the child's arguments and call :func:`exit_with_owner` first thing in the child. Keep
    the object until every child has ended, then :meth:`close` it (closing early ends the children). With the
    ``fork`` start method the child also inherits the write end; pass :attr:`writer_fd` to :func:`exit_with_owner`
    there so the child closes its copy (any other process forked from the owner keeps the lifeline open).
    """

    def __init__(self, ctx: Any) -> None:
        # ctx: a multiprocessing context (its Pipe is the module's; typeshed's BaseContext types it loosely).
        reader, writer = ctx.Pipe(duplex=False)
        self.reader: Connection = reader
        self._writer: Connection = writer

    @property
    def writer_fd(self) -> int:
        """The write end's file descriptor (for a child started with ``fork``, which inherits it)."""
        return self._writer.fileno()

    def close(self) -> None:
        """Cut the lifeline: every child still tied to it ends (idempotent)."""
        self._writer.close()
        self.reader.close()


def exit_with_owner(reader: Connection, inherited_writer_fd: int | None = None) -> None:
    """In a child: end this process (SIGKILL to itself) as soon as the owner's end of the lifeline is closed.

    ``inherited_writer_fd``: the write end this child inherited by ``fork`` (:attr:`Lifeline.writer_fd`), closed
    here first — a child holding a write end itself would never see the end of the file.
    """
    if inherited_writer_fd is not None:
        os.close(inherited_writer_fd)

    def watch() -> None:
        while True:
            try:
                reader.recv_bytes()  # nothing is ever sent: this returns only by raising at end-of-file
            except (EOFError, OSError):
                break
        # SIGKILL, as the parent-death signal would: an orphan has nothing worth cleaning up, and no handler the
        # process installed may delay it.
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watch, name="shiftrl-lifeline", daemon=True).start()


def in_fork_server_preload() -> bool:
    """Whether the calling code runs inside multiprocessing's fork server while it imports its preload modules."""
    forkserver = sys.modules.get("multiprocessing.forkserver")
    if forkserver is None:
        return False
    server_main = forkserver.main.__code__
    frame: FrameType | None = sys._getframe(1)
    while frame is not None:
        if frame.f_code is server_main:
            return True
        frame = frame.f_back
    return False
