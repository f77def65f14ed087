"""Expected errors: the CLI prints them as one line and exits with their code, never a traceback."""


class SoarError(Exception):
    """A domain error (missing expert data, bad dataset, failed run): exit code 1."""

    exit_code = 1


class UsageError(SoarError):
    """Bad command-line input (unknown name, impossible value): exit code 2."""

    exit_code = 2
