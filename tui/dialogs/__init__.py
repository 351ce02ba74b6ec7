"""Modal screens: open a curve, export, confirm."""
