"""Subcommands of ./drumdem: one module each, discovered by drumdem.cli."""
