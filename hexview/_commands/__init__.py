"""Subcommands of the ``hexview`` CLI (private; the public API is the ``hexview`` package)."""
