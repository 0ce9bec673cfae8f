"""Gait data in: dataset registry, readers, preprocessing to periodic gait cycles."""
