"""Thin typer wrappers, one module per subcommand; each defines ``register(app)``."""
