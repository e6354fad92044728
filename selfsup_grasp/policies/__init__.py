"""Grasp policies: given an observation, choose a planar grasp (x, y, theta)."""
