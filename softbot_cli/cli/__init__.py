"""Command-line interface: one typer module per command group. The CLI parses and delegates."""
