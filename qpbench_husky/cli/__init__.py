"""Command-line interface: one module per command, registered in ``cli/main.py`` (layer: cli)."""
