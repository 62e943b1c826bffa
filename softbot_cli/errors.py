"""Exceptions that the CLI turns into one-line messages and exit codes."""


class SoftbotError(Exception):
    """Base class: message is shown to the user as one line."""

    exit_code = 1


class UserError(SoftbotError):
    """Bad input: usage, configuration, file (exit 2)."""

    exit_code = 2


class RuntimeFault(SoftbotError):
    """Runtime failure: solver did not converge, hardware fault (exit 1)."""

    exit_code = 1


class ConvergenceError(RuntimeFault):
    """A nonlinear solve did not reach its tolerance."""
