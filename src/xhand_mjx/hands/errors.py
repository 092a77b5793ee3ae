"""Errors raised for bad hand input (files, mappings, specs)."""


class HandError(ValueError):
    """A hand file, mapping or spec is wrong. The message names the file and the problem."""
