"""touchloc: feel where a robot arm was hit from its joint torques, and recover."""

__version__ = "0.1.0"
