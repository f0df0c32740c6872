"""Command groups of the `stridelab` CLI: one module each, each with `register(subparsers)`.

`NOT_COMMANDS` names the modules here that are shared by the commands rather than commands
themselves (app.cli skips them, and does not import them for `stridelab --help`)."""

NOT_COMMANDS = frozenset({"session"})
