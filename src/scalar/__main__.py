"""``python -m scalar``: the CLI, as the experiment runner starts each run."""

from scalar.cli.main import main

main()
