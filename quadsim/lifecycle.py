"""Signals and child processes: an interrupt is one clean exit, and no child outlives its parent.

The command line turns SIGINT, SIGTERM and SIGHUP into :class:`quadsim.errors.Interrupted` in the
main thread, so that every ``finally`` runs (temporaries removed, children ended) before it says
in one line what was kept. Children (the recording writer, video workers) call
:func:`become_child` first: they leave interrupts to their parent and die with it, even when the
parent is killed with SIGKILL and can clean nothing up.

Only the standard library is imported here.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

from quadsim.errors import Interrupted

_PR_SET_PDEATHSIG = 1  # linux/prctl.h
WATCH_INTERVAL = 0.5  # s between checks that the parent still runs (where the kernel cannot tell us)
_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


@contextlib.contextmanager
def interrupts_raise() -> Iterator[None]:
    """Inside: SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` in the main thread.

    Only the first signal raises; later ones are ignored while the clean-up it started runs (a
    second Ctrl-C would otherwise interrupt the removal of temporaries). The previous handlers
    are restored on leaving. Outside the main thread this does nothing (Python delivers signals
    to the main thread only).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    fired: list[int] = []

    def handler(signum: int, frame: object) -> None:
        if fired:
            return
        fired.append(signum)
        raise Interrupted(signum)

    previous = {}
    for signum in _SIGNALS:
        previous[signum] = signal.getsignal(signum)
        signal.signal(signum, handler)
    try:
        yield
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def become_child(parent_pid: int) -> None:
    """Call first in a child process: leave interrupts to the parent and die with it.

    SIGINT is ignored (a Ctrl-C reaches every process of the terminal's group; the parent decides
    and ends its children) and SIGTERM ends the child at once. On Linux the kernel sends the child
    SIGKILL when its parent dies; elsewhere a thread checks every :data:`WATCH_INTERVAL` seconds
    that the parent still runs.

    Args:
      parent_pid: the pid of the process that started this one.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "SIGHUP"):
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
    watched_by_kernel = False
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            watched_by_kernel = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    if os.getppid() != parent_pid:  # the parent died before the kernel was told to watch it
        os._exit(1)
    if not watched_by_kernel:
        threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True, name="quadsim-watch-parent").start()


def _watch_parent(parent_pid: int) -> None:
    event = threading.Event()
    while not event.wait(WATCH_INTERVAL):
        if os.getppid() != parent_pid:
            os._exit(1)
