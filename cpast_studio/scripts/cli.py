"""What every ns-* command shares: user errors as one line and exit status 2."""

from __future__ import annotations

import os
import sys
from typing import Callable

from cpast_studio.utils.errors import CpastUserError


def run_cli(main: Callable[[], None]) -> None:
    """Run `main`; a CpastUserError prints `error: <message>` and exits 2 (the traceback only
    with CPAST_DEBUG=1), Ctrl-C exits 130."""
    try:
        main()
    except CpastUserError as error:
        if os.environ.get("CPAST_DEBUG"):
            raise
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        sys.exit(130)


def run_command(command_type) -> None:
    """Parse a command dataclass (with a `main()` method) from the command line and run it."""

    def parse_and_run() -> None:
        import tyro

        tyro.cli(command_type).main()

    run_cli(parse_and_run)
