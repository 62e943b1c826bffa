"""`python -m softbot_cli …`: the `softbot` command."""

from softbot_cli.cli.main import main

main()
