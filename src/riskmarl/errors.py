"""Exceptions raised for bad input.

Every error that a user can cause (a config value, a CLI flag, an action, a file) is raised as a
subclass of :class:`RiskmarlError`. Its message is one line that names the field, the value found
and what is allowed. The command-line tool prints that line and exits with status 2, without a
traceback.
"""

from __future__ import annotations


class RiskmarlError(ValueError):
    """Base class of every user-facing error of riskmarl."""


class ConfigError(RiskmarlError):
    """A configuration value is invalid (names the field, the value and what is allowed)."""


class ActionError(RiskmarlError):
    """An action passed to an environment is invalid (names the agent, the value and the range)."""


class DatasetError(RiskmarlError):
    """A dataset file failed validation (names the file, the field, expected and found)."""


class CheckpointError(RiskmarlError):
    """A checkpoint or run folder is missing, foreign or inconsistent."""


class StorageError(RiskmarlError):
    """A file could not be written (a full disk, a read-only folder); the previous version is intact."""
