"""Exception hierarchy of depthkey.

Every error depthkey raises for bad input derives from :class:`DepthKeyError`, so a
caller (the CLI, the Blender add-on) can catch one root and show its one-line message.
The subclasses also derive from the matching built-in so that ``except ValueError``
keeps working for library users.
"""

from __future__ import annotations

__all__ = [
    "DepthKeyError",
    "PlateError",
    "CalibrationError",
    "ColorEncodingError",
    "ParameterError",
    "MissingDependencyError",
    "OutputError",
]


class DepthKeyError(Exception):
    """Root of every error depthkey raises on purpose."""


class PlateError(DepthKeyError, ValueError):
    """A plate file is missing, unreadable or does not follow the plate format."""


class CalibrationError(DepthKeyError, ValueError):
    """Calibration data is missing, malformed or degenerate (e.g. a singular matrix)."""


class ColorEncodingError(DepthKeyError, ValueError):
    """An unknown or unsupported colour encoding was named."""


class ParameterError(DepthKeyError, ValueError):
    """A function argument has the wrong shape, type or value."""


class MissingDependencyError(DepthKeyError, ImportError):
    """An optional dependency needed for the requested feature is not installed."""


class OutputError(DepthKeyError, OSError):
    """An output file cannot be written."""
