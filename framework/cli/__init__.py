"""The command line: ``linkbench`` and its commands (typer), and the console tables."""
