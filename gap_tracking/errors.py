"""The package's exception family.

Cores raise these; nodes catch them at the callback boundary, log once and
count them; the CLI turns them into one line on stderr and exit code 2.
"""


class GapTrackingError(Exception):
    """Base of every error this package raises on purpose."""


class ConfigError(GapTrackingError, ValueError):
    """A parameter is missing, of the wrong type, NaN or out of range."""


class BagError(GapTrackingError):
    """A bag is missing, empty, truncated, foreign or lacks a topic."""


class FrameError(GapTrackingError):
    """An image has an encoding, size or layout the measurement cannot use."""


class ScenarioError(GapTrackingError):
    """An unknown scenario or an invalid scenario argument."""


class WeightsError(GapTrackingError):
    """A BP compensator weights file is missing, corrupt or does not fit."""


class SuiteError(GapTrackingError):
    """A regression suite file is malformed, names an unknown metric or a missing bag."""
