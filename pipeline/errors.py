"""Exception tree of benchcal.

Every error a user can cause is a :class:`BenchcalError`; the CLI turns it into one line on stderr and a
non-zero exit code.  Each subclass also derives from the matching builtin so that library callers can catch
``ValueError`` or ``OSError`` as usual.
"""


class BenchcalError(Exception):
    """Base of every error benchcal raises on bad input."""


class ParameterError(BenchcalError, ValueError):
    """A bench parameter, gain, gear or requirement is missing, unknown, mistyped or out of range."""


class ConfigError(BenchcalError, ValueError):
    """A configuration file (TOML) cannot be read or has the wrong shape."""


class SignalError(BenchcalError, ValueError):
    """A signal is missing, malformed or unusable (non-monotonic time, NaN, gaps, ...)."""


class FormatError(BenchcalError, ValueError):
    """A log or processed file cannot be decoded."""
