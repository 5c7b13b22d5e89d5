"""navcore: terrain mapping and safe landing site detection (Mars Science Helicopter method)."""

__version__ = "0.1.0"
