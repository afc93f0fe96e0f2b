"""The one error type for problems a user can cause (bad data, bad files, bad flags)."""


class CpastUserError(Exception):
    """A problem with the user's input; the CLI prints its message as one line and exits 2."""
