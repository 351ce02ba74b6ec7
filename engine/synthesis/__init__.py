"""Synthesis: sampling grids, selection, the candidate pool, the pipeline and the retrieval generator."""
