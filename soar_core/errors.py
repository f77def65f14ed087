"""Expected errors: the CLI prints them as one line and exits with their code, never a traceback."""


class SoarError(Exception):
    """A domain error (missing expert data, bad dataset, failed run): exit code 1."""

    exit_code = 1


class UsageError(SoarError):
    """Bad command-line input (unknown name, impossible value): exit code 2."""

    exit_code = 2


def did_you_mean(word: str, options: list[str] | tuple[str, ...]) -> str:
    """" (did you mean 'x'?)" for the nearest of `options`, or "" when none is close."""
    import difflib

    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""
