"""SIGTERM and SIGINT, the signals `kill`, `docker stop`, systemd, SLURM and Ctrl-C send.

Outside training a stop signal raises in the main thread (SIGINT: KeyboardInterrupt, SIGTERM:
`Terminated`), so `finally` blocks and temporary folders clean up and an ns-* command exits with
128 + the signal's number (130, 143). During training `DeferredStop` only notes the signal: the
step under way finishes and the trainer saves before it stops.

pycolmap installs glog's failure-signal handler when it is imported, and that handler answers
SIGTERM with a C++ stack dump: `reinstall_python_handlers()` puts Python's handlers back.
"""

from __future__ import annotations

import os
import signal
import threading
from typing import Optional

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Terminated(BaseException):
    """SIGTERM, raised as Python raises KeyboardInterrupt for SIGINT (not caught by `except Exception`)."""


def exit_status(signum: int) -> int:
    """The shell's status for a process stopped by `signum`: 130 for SIGINT, 143 for SIGTERM."""
    return 128 + int(signum)


def signal_name(signum: int) -> str:
    return signal.Signals(signum).name


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _raise_terminated(signum, frame) -> None:
    raise Terminated()


def raise_on_sigterm() -> None:
    """SIGTERM raises `Terminated` in the main thread from now on."""
    if _in_main_thread():
        signal.signal(signal.SIGTERM, _raise_terminated)


def reinstall_python_handlers() -> None:
    """Install Python's handlers of the stop signals again, over any a C library put in place."""
    if not _in_main_thread():
        return
    for signum in STOP_SIGNALS:
        handler = signal.getsignal(signum)
        if handler is not None:  # None: not installed from Python, nothing to restore
            signal.signal(signum, handler)


def ignore_stop_signals() -> None:
    """For a process that is already on its way out: a stop signal changes nothing any more."""
    if _in_main_thread():
        for signum in STOP_SIGNALS:
            signal.signal(signum, signal.SIG_IGN)


class DeferredStop:
    """Within the block a stop signal only sets `signum` (the first one received); a later one
    says on stderr that the stop is under way. Outside the main thread signals never arrive, and
    this does nothing."""

    def __init__(self, speaks: bool = True) -> None:
        self.signum: Optional[int] = None
        self.speaks = speaks  # False in the extra processes of a multi-device run
        self._previous: dict = {}

    def __enter__(self) -> "DeferredStop":
        if _in_main_thread():
            self._previous = {signum: signal.getsignal(signum) for signum in STOP_SIGNALS}
            for signum in STOP_SIGNALS:
                signal.signal(signum, self._note)
        return self

    def _note(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum
        elif self.speaks:  # os.write: a signal handler may interrupt a print
            os.write(2, f"\n{signal_name(signum)} again: already stopping, the checkpoint is being written\n".encode())

    def __exit__(self, *exc_info) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
