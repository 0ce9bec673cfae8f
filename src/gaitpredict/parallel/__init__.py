"""Evaluation backends behind one interface: serial, local process pool, Ray."""
