"""The package's own exceptions, raised at its boundaries (data, actions, configuration)."""

from __future__ import annotations


class TclflexError(Exception):
    """Base class of every error tclflex raises on bad input."""


class DataError(TclflexError):
    """A district folder or file is missing, malformed or physically impossible.

    The message names the file, and where it applies the column and the row.
    """


class ActionsError(TclflexError):
    """An actions array or actions CSV does not fit the district or the simulated period."""


class ConfigError(TclflexError):
    """An option or configuration value is out of its allowed range."""


class BackendError(TclflexError):
    """A worker of a parallel backend died or failed; the run is abandoned and no result is returned."""


class NumericalError(TclflexError):
    """A pass's state became NaN or infinite; the message names the first hour and the quantity."""
