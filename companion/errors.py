"""Errors that reach the user as one line and an exit code, never as a traceback."""

from __future__ import annotations

EXIT_USAGE = 2  # bad command line, configuration or scenario
EXIT_RUNTIME = 1  # a run that could not complete (link lost at start, device missing, ...)
EXIT_INTERRUPTED = 130  # stopped by Ctrl-C before its end (128 + SIGINT, as the shell reports it)


class UsageError(Exception):
    """Bad input from the user (arguments, config, scenario): one line, exit code 2."""

    exit_code = EXIT_USAGE


class RuntimeFailure(Exception):
    """A run that cannot go on (device missing, no heartbeat): one line, exit code 1."""

    exit_code = EXIT_RUNTIME
