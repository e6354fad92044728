"""Pinto & Gupta (2016): the 18-head patch CNN, its multi-stage training, its policies, and the paper's baselines."""
