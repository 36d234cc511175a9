"""One module per ``hilgait`` subcommand, each with ``register(subparsers)``."""
