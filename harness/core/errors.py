"""Errors the CLI reports as one clear message (no traceback): bad input, missing system pieces."""


class HarnessError(Exception):
    """Base of every error whose message tells the user what to fix."""


class ConfigError(HarnessError):
    """A suite, profile or config value is malformed; the message names the file and field."""


class IncompatibleError(HarnessError):
    """A (method, suite) pair whose capabilities do not fit."""


class SimulatorUnavailable(HarnessError):
    """A simulator failed to start; the message names the missing system package and the fix."""


class StoreError(HarnessError):
    """A run folder is inconsistent with the command (different suite, corrupt log)."""
