"""Errors that safedrive reports to the user as one line."""


class ConfigError(ValueError):
    """A config value that is not allowed. The message is one line naming the key."""
