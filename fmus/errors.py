"""The root of the fmus package's exceptions: an FMU that cannot be built, or a failure
inside the model an FMU wraps."""


class FmuError(Exception):
    """An FMU of the set cannot be built, or its wrapped model failed."""
