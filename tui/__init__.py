"""smoothsynth's user interfaces: the console script (`tui.cli`) and, later, the Textual app."""
