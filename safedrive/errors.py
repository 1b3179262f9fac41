"""Errors that safedrive reports to the user as one line."""


class ConfigError(ValueError):
    """A config value that is not allowed. The message is one line naming the key."""


class NonFiniteError(RuntimeError):
    """A NaN or inf in the loss or the parameters: the run stops, its last good checkpoint untouched."""
