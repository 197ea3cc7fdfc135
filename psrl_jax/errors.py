"""Why a run stopped: the exceptions of the runner and its planning, each with a message that says
what to do."""

from __future__ import annotations


class Interrupted(Exception):
    """A signal stopped the run after a checkpoint; resume it from `folder`."""

    def __init__(self, folder, evals_done: int):
        super().__init__(f"interrupted after {evals_done} evaluation(s); checkpoint in {folder}")
        self.folder, self.evals_done = folder, evals_done


class RunFailed(Exception):
    """A run that cannot go on; the message says why and what to change."""


class NonFinite(RunFailed):
    """A loss or a parameter became NaN or infinite."""


class MemoryTooSmall(RunFailed):
    """The agents do not fit in the device's memory: not even one, or not in the groups that
    `chunk` or existing checkpoints fix."""


class CheckpointFailed(RunFailed):
    """A checkpoint could not be written; the run stops, keeping the last one that was."""


class PlanMismatch(RunFailed):
    """A resumed run's checkpoints were made with groups this machine cannot run."""
