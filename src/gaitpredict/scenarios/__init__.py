"""Prediction scenarios as data: the scenario file, its reader and writer, the built-in scenarios."""
