"""CLI commands, one module each; every module has ``register(app: typer.Typer)``."""

COMMAND_MODULES = ("backends", "run", "links", "light", "report", "animate", "compare",
                   "scenarios", "check", "profile", "archive")
