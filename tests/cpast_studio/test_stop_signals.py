"""Stop signals: noted, not raised, while training; raised as exceptions elsewhere; and no C++
stack dump from pycolmap's signal handler once the project's pycolmap import is used."""

import os
import signal
import subprocess
import sys
import textwrap

import pytest

from cpast_studio.utils.stop_signals import DeferredStop, Terminated, raise_on_sigterm


def test_deferred_stop_notes_the_first_signal_and_survives_more(capfd):
    before = signal.getsignal(signal.SIGTERM)
    with DeferredStop() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)  # a second signal, as during the save: nothing raised
        assert stop.signum == signal.SIGTERM
    assert signal.getsignal(signal.SIGTERM) is before
    assert "SIGINT again: already stopping" in capfd.readouterr().err


def test_sigterm_raises_terminated_outside_training():
    before = signal.getsignal(signal.SIGTERM)
    try:
        raise_on_sigterm()
        with pytest.raises(Terminated):
            os.kill(os.getpid(), signal.SIGTERM)
            signal.sigtimedwait([], 0.1)  # give the handler a bytecode boundary to run at
    finally:
        signal.signal(signal.SIGTERM, before)


def run_command_that_gets_sigterm(pycolmap_import: str) -> subprocess.CompletedProcess:
    """An ns-* command (run_cli) that imports pycolmap and is then sent SIGTERM."""
    script = textwrap.dedent(f"""
        import os, signal, time
        from cpast_studio.utils.cli import run_cli

        def main():
            {pycolmap_import}
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(10)
            print("not stopped")

        run_cli(main)
    """)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)


def test_sigterm_after_importing_pycolmap_exits_143_without_a_stack_dump():
    result = run_command_that_gets_sigterm("from cpast_studio.utils.pycolmap_import import pycolmap")
    assert result.returncode == 143, result.stderr
    assert result.stderr == "" and "not stopped" not in result.stdout


def test_a_plain_pycolmap_import_would_dump_the_stack():
    # What the project's import guards against (so the test above can fail): glog's handler.
    result = run_command_that_gets_sigterm("import cv2, pycolmap")
    assert result.returncode != 143 and "SIGTERM" in result.stderr
