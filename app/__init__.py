"""navcoach: teach a robot to drive by playing a browser game."""

__version__ = "0.1.0"
