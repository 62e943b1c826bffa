"""`python -m softbot …`: the `softbot` command."""

from softbot.cli.main import main

main()
