"""The root of the models package's exceptions (one root per package, docs/design.md)."""


class ModelsError(Exception):
    """A parameter file that cannot be used, or the compiled plant that cannot be loaded."""
