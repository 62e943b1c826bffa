"""Running the real `softbot` entry point (error mapping included) inside a test."""

from __future__ import annotations

import sys

import pytest

from softbot_cli.cli.main import main


def run_main(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """`softbot ARGS…` through main(): (exit code, stdout, stderr)."""
    monkeypatch.setattr(sys, "argv", ["softbot", *args])
    with pytest.raises(SystemExit) as e:
        main()
    out = capsys.readouterr()
    code = e.value.code
    return (0 if code is None else int(code)), out.out, out.err
