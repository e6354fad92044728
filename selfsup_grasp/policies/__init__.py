"""Grasp policies: given an observation, choose a grasp (planar or SE(3)); the interface, random policies, names."""
