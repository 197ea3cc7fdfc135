"""The exceptions psrl-jax raises on purpose, each with a message that says what to do: bad input
(a config value, a broken file, a folder in use), and why a run stopped.

This module imports nothing of psrl-jax, so that every layer can raise them; config.py gives
ConfigError its usual name, psrl_jax.config.ConfigError."""

from __future__ import annotations


class ConfigError(ValueError):
    """Bad input, found before anything is compiled; the message names the key (or file) and what is
    allowed. The command lines print it as one line and exit with code 2."""


class BrokenFile(ConfigError):
    """A file psrl-jax reads that is missing, cut short, edited or of another version's schema; the
    message names the file, what is wrong and what to do (files.read)."""

    def __init__(self, name: str, problem: str, fix: str = ""):
        super().__init__(f"{name} {problem}" + (f"; {fix}" if fix else ""))
        self.name, self.problem, self.fix = name, problem, fix


class FolderInUse(ConfigError):
    """Another process trains into the run folder (its lock: folder_lock.py)."""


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
