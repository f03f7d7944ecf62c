"""The exception the library raises for bad input; the CLI prints it on one line."""


class MirrorenvError(ValueError):
    """Invalid user input: a file, a parameter or a value. The message names it."""
