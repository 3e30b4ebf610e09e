"""Internals of :mod:`hexview.trajectory` (ruckig chaining, the validation kernel)."""
