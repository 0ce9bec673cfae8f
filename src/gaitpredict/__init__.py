"""gaitpredict: predictive gait simulation by forward physics and CMA-ES over reference curves."""

__version__ = "0.1.0"
