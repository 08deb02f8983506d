"""Values from a user's Python file: ``"path/to/file.py:NAME"`` (a scene, a scheme, ...).

The file is Python and runs with the user's rights, as ``python file.py`` would. What it raises
while it loads, or a function it names while it is called, becomes one
:class:`~jaxsph.JaxsphError` line (:func:`~jaxsph._errors.call_user_code`).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from ._errors import JaxsphError, call_user_code


def is_file_spec(text) -> bool:
    """Whether ``text`` names a Python file (``file.py`` or ``file.py:NAME``), not a registered name."""
    return isinstance(text, str) and (text.endswith(".py") or ".py:" in text)


def load_named(spec: str, cls: type, kind: str):
    """The value ``NAME`` of type ``cls`` defined in the user's file ``"path/to/file.py:NAME"``.

    ``NAME`` may be a ``cls`` value or a function of no arguments returning one. Without
    ``:NAME`` the file must define exactly one ``cls`` value. ``kind`` names it in messages
    ("scene", "scheme").
    """
    path_text, _, attr = spec.partition(".py:") if ".py:" in spec else (spec[:-3], "", "")
    path = Path(path_text + ".py")
    if not path.is_file():
        raise JaxsphError(f"{kind} file {str(path)!r} not found")
    module_name = f"_jaxsph_user_{kind}_{abs(hash(str(path.resolve())))}"
    loader = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(loader)
    sys.modules[module_name] = module
    try:
        call_user_code(f"loading {path}", loader.loader.exec_module, module)
    finally:
        sys.modules.pop(module_name, None)
    found = {k: v for k, v in vars(module).items() if isinstance(v, cls)}
    if not attr:
        if len(found) != 1:
            raise JaxsphError(f"{path} defines {len(found)} {kind}s ({', '.join(found) or 'none'}); "
                              f"name one: {path}:NAME")
        return next(iter(found.values()))
    if not hasattr(module, attr):
        raise JaxsphError(f"{path} defines no {attr!r} ({kind}s there: {', '.join(found) or 'none'})")
    value = getattr(module, attr)
    called = callable(value) and not isinstance(value, cls)
    if called:
        value = call_user_code(f"{path}:{attr}()", value)
    if not isinstance(value, cls):
        what = f"{attr}() returned" if called else f"{attr} is"
        raise JaxsphError(f"{path}: {what} a value of type {type(value).__name__}, not a "
                          f"jaxsph.{cls.__name__}")
    return value
