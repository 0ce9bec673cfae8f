"""Gait prediction: CMA-ES over the reference curves, scored by forward simulation."""
