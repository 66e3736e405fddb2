"""CLI commands, one command per module; every module has ``register(app: typer.Typer)``, and
the options they share are ``framework.cli.options``'s."""

COMMAND_MODULES = ("backends", "run", "links", "render", "solve", "report", "animate", "figure7",
                   "compare", "scenarios", "check", "profile", "archive", "memory",
                   "quality")
