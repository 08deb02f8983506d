"""The exception jaxsph raises for bad input, its warning for a run that will not give what its
options suggest, and the check of a numeric setting."""

import math


class JaxsphError(ValueError):
    """Bad input: the message names the problem (the CLI prints it as one line)."""


class JaxsphWarning(UserWarning):
    """A combination that runs but does not give what its options suggest (e.g. explicit Euler
    at second order, which is first order in time)."""


def real_number(value, what: str, *, above=None, at_least=None) -> float:
    """``float(value)``, or one :class:`JaxsphError` naming ``what`` when the value is not a real
    number (a string, a bool, an array of several values), not finite, or not ``> above`` /
    ``>= at_least``."""
    if isinstance(value, (bool, str, bytes)):
        raise JaxsphError(f"{what} must be a number, got {value!r}")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise JaxsphError(f"{what} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise JaxsphError(f"{what} must be finite, got {number:g}")
    if above is not None and not number > above:
        bound = "positive" if above == 0 else f"above {above:g}"
        raise JaxsphError(f"{what} must be {bound}, got {number:g}")
    if at_least is not None and not number >= at_least:
        raise JaxsphError(f"{what} must be at least {at_least:g}, got {number:g}")
    return number
