"""Scenes from a user's Python file (a user's code reports its errors through
:func:`jaxsph._errors.call_user_code`)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from .._errors import JaxsphError, call_user_code
from .scene import Scene


def load_scene_file(spec: str) -> Scene:
    """Load the scene ``NAME`` defined in a user's Python file, ``"path/to/file.py:NAME"``.

    ``NAME`` may be a :class:`Scene` or a function of no arguments returning one. Without
    ``:NAME`` the file must define exactly one :class:`Scene`.
    """
    path_text, _, attr = spec.partition(".py:") if ".py:" in spec else (spec[:-3], "", "")
    path = Path(path_text + ".py")
    if not path.is_file():
        raise JaxsphError(f"scene file {str(path)!r} not found")
    module_name = f"_jaxsph_user_scene_{abs(hash(str(path.resolve())))}"
    loader = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(loader)
    sys.modules[module_name] = module
    try:
        call_user_code(f"loading {path}", loader.loader.exec_module, module)
    finally:
        sys.modules.pop(module_name, None)
    found = {k: v for k, v in vars(module).items() if isinstance(v, Scene)}
    if not attr:
        if len(found) != 1:
            raise JaxsphError(f"{path} defines {len(found)} scenes ({', '.join(found) or 'none'}); "
                              f"name one: {path}:NAME")
        return next(iter(found.values()))
    if not hasattr(module, attr):
        raise JaxsphError(f"{path} defines no {attr!r} (scenes there: {', '.join(found) or 'none'})")
    value = getattr(module, attr)
    called = callable(value) and not isinstance(value, Scene)
    if called:
        value = call_user_code(f"{path}:{attr}()", value)
    if not isinstance(value, Scene):
        what = f"{attr}() returned" if called else f"{attr} is"
        raise JaxsphError(f"{path}: {what} a value of type {type(value).__name__}, not a jaxsph.Scene")
    return value
