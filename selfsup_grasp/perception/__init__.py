"""Perception: what a robot can compute from its camera images alone."""
