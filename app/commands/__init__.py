"""Command groups of the `stridelab` CLI: one module each, each with `register(subparsers)`."""
