"""smoothsynth's user interfaces: the console script (`tui.cli`) and the Textual app (`tui.app`)."""
