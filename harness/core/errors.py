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


class RemotePolicyError(HarnessError):
    """A remote policy server (openpi, GR00T) was down, slow, or answered something unusable. `reason`
    says which ("connection refused to ws://127.0.0.1:8000", "timeout after 2.0 s", "malformed reply: ...").
    Not a SimulatorUnavailable: the episode is logged as failed with the reason and the run goes on."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(reason + (f"\n{detail}" if detail else ""))
        self.reason, self.detail = reason, detail


# Why an episode failed for a fault rather than for running out of time ("timeout": the horizon reached).
FAULT_REASONS = ("sim_crash", "sim_hang", "nan_obs", "bad_action", "policy_error", "worker_died", "remote_error")


class EpisodeFault(HarnessError):
    """An episode that could not go on: its simulator raised or hung, an observation held NaN, the policy
    raised or returned something the task cannot execute, its worker died. `reason` is one of
    FAULT_REASONS (the record's `failure`); `detail` says what happened. The runner logs the episode as
    failed with both, and the run goes on with the other units."""

    def __init__(self, reason: str, detail: str = "") -> None:
        if reason not in FAULT_REASONS:
            raise ValueError(f"fault reason {reason!r}: one of {', '.join(FAULT_REASONS)}")
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason, self.detail = reason, detail


class EpisodeTimeout(EpisodeFault):
    """The episode ran past its wall-clock limit (the suite's `episode_timeout_s`)."""

    def __init__(self, limit_s: float) -> None:
        super().__init__("sim_hang", f"the episode ran past its wall-clock limit of {limit_s:g} s")
        self.limit_s = limit_s


def abridged(value) -> str:
    """repr(value) cut to a readable size for an error message: input from a file can be a structure of
    millions of items (YAML aliases), and the message must stay one line a person reads."""
    import reprlib

    r = reprlib.Repr()  # keyword arguments need Python 3.12
    r.maxlevel, r.maxlist, r.maxdict, r.maxstring, r.maxother = 3, 8, 8, 120, 120
    return r.repr(value)
