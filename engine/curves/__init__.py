"""Curves: geometry, cubic B-splines, the DTW target, curve files (CSV/TSV/text, JSON, NPY, SVG)."""
