"""Errors that reach the user as one clear line (the CLI prints them and exits with code 2)."""

from __future__ import annotations


class PegError(Exception):
    """Base of every error peg reports to the user without a traceback."""


class UnknownNameError(PegError, ValueError):
    """A name (environment, preset, goal picker, ...) that is not one of the valid choices."""


class MissingExtraError(PegError, ImportError):
    """A component needs an optional dependency group (pip extra) that is not installed."""


class ConfigError(PegError, ValueError):
    """A config value no run can use, or a config that conflicts with a saved run."""


class RunDirError(PegError):
    """A run directory that cannot be used (not writable, a file, damaged beyond recovery)."""


class NumericalFaultError(PegError):
    """Too many consecutive updates produced non-finite losses or gradients."""


class WriteError(RunDirError):
    """A file of the run directory could not be written (disk full, quota, read-only)."""


class GoalError(PegError, ValueError):
    """A goal an environment cannot take (outside its goal bounds, or where no agent can be)."""
