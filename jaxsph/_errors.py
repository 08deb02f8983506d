"""The exception jaxsph raises for bad input, its warning for a run that will not give what its
options suggest, the check of a numeric setting, and one-line errors from a user's code."""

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


def call_user_code(where: str, fn, *args):
    """Call a user's function; whatever it raises becomes a one-line :class:`JaxsphError` that
    says ``where`` (a jaxsph error keeps its text behind that prefix)."""
    try:
        return fn(*args)
    except JaxsphError as err:
        raise JaxsphError(f"{where}: {err}") from None
    except Exception as err:  # the user's code: report it in one line
        raise JaxsphError(f"{where} failed: {type(err).__name__}: {err}") from None
    except SystemExit as err:  # sys.exit() in a scene file or callback is not the run's exit
        raise JaxsphError(f"{where} called sys.exit({err.code!r}); a scene file and its "
                          "callbacks must return values, not exit") from None
