"""What every ns-* command shares: user errors as one line and exit status 2; SIGINT and SIGTERM
exit 130 and 143 without a traceback; a note when nerfstudio is installed beside cpast."""

from __future__ import annotations

import importlib.util
import os
import signal
import sys
from typing import Callable

from cpast_studio.utils.errors import CpastUserError
from cpast_studio.utils.stop_signals import Terminated, exit_status, raise_on_sigterm

DEBUG_FLAG = "--debug"
"""Shows the traceback of a user error (any ns-* command; CPAST_DEBUG=1 does the same)."""


def _take_debug_flag() -> bool:
    if DEBUG_FLAG in sys.argv[1:]:
        sys.argv[1:] = [argument for argument in sys.argv[1:] if argument != DEBUG_FLAG]
        os.environ["CPAST_DEBUG"] = "1"  # for the processes a multi-device run starts
    return bool(os.environ.get("CPAST_DEBUG"))


def run_cli(main: Callable[[], None]) -> None:
    """Run `main`; a user error (CpastUserError, or a file the OS refuses) prints
    `error: <message>` and exits 2 (the traceback only with --debug), Ctrl-C exits 130 and
    SIGTERM 143 (after `finally` blocks ran: temporary files go, written files stay whole)."""
    debug = _take_debug_flag()
    raise_on_sigterm()
    _note_nerfstudio_beside()
    try:
        main()
    except (CpastUserError, OSError) as error:
        if debug:
            raise
        print(f"error: {_one_line(error)}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        sys.exit(exit_status(signal.SIGINT))
    except Terminated:
        sys.exit(exit_status(signal.SIGTERM))


NERFSTUDIO_NOTE = (
    "note: nerfstudio is installed here too; these ns-* commands are cpast's (installing cpast replaced "
    "nerfstudio's). To keep both, give each its own environment; python -m cpast_studio.scripts.train "
    "(and .eval_mesh, .extract_mesh, ...) always runs cpast's."
)


def _note_nerfstudio_beside() -> None:
    """Both install ns-train, ns-render, ns-eval, ns-viewer and ns-process-data: the one installed
    last owns them, so a user who also has nerfstudio should know which one runs."""
    if importlib.util.find_spec("nerfstudio") is not None:
        print(NERFSTUDIO_NOTE, file=sys.stderr)


def _one_line(error: Exception) -> str:
    if isinstance(error, OSError) and error.filename is not None:
        return f"{error.filename}: {error.strerror or error}"
    return " ".join(str(error).split())


def run_command(command_type) -> None:
    """Parse a command dataclass (with a `main()` method) from the command line and run it."""

    def parse_and_run() -> None:
        import tyro

        tyro.cli(command_type).main()

    run_cli(parse_and_run)
