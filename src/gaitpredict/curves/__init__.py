"""Curves: periodic C2 NURBS per coordinate, their fitting, and the modification space."""
