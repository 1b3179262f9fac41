"""Errors that safedrive reports to the user as one line."""

import argparse


class ConfigError(ValueError):
    """A config value that is not allowed. The message is one line naming the key."""


class NonFiniteError(RuntimeError):
    """A NaN or inf in the loss or the parameters: the run stops, its last good checkpoint untouched."""


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, ``error: ...``, with exit code 2 (no usage block)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"error: {message}\n")
