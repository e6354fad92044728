"""Evaluation: rates with intervals, label-noise reports, tables."""
