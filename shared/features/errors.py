"""The error every feature extractor raises on malformed input."""


from shared.errors import SaguriError


class FeatureError(SaguriError, ValueError):
    """Raw sensor data of the wrong shape, dtype or content (the message names the problem)."""
