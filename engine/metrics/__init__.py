"""Metrics: DTW (plain and invariant) and the smoothness loss with its extra metrics."""
