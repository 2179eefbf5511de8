"""torobo_sim: a MuJoCo testbed for predictive-coding physical human-robot interaction."""

__version__ = "0.1.0"
