"""The error every feature extractor raises on malformed input."""


class FeatureError(ValueError):
    """Raw sensor data of the wrong shape, dtype or content (the message names the problem)."""
