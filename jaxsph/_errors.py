"""The one exception type jaxsph raises for bad input."""


class JaxsphError(ValueError):
    """Bad input: the message names the problem (the CLI prints it as one line)."""
