"""Exceptions raised for user mistakes: each carries one clear line for the CLI."""


class RhncError(Exception):
    """Base class for errors caused by input (configs, files, arguments, states)."""


class ConfigError(RhncError, ValueError):
    """A task configuration field is missing, unknown or out of its allowed range."""


class ControllerFileError(RhncError, ValueError):
    """A controller file is truncated, corrupt, foreign, from a newer version or malformed."""


class InputError(RhncError, ValueError):
    """An argument, target file or state given by the user is invalid."""


class TrainingError(RhncError, RuntimeError):
    """Training diverged (non-finite cost)."""
