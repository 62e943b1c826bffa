"""`softbot build`: mesh the robot and report its size."""
from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    @app.command()
    def build() -> None:
        """(being written)"""
