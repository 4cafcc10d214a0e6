"""gaitkit: physics-based prediction of human walking (after Xiang et al. 2009)."""

__version__ = "0.1.0"
