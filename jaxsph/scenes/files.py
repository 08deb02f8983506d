"""Scenes from a user's Python file (:func:`jaxsph._user_files.load_named`; a user's code reports
its errors through :func:`jaxsph._errors.call_user_code`)."""

from __future__ import annotations

from .._errors import call_user_code
from .._user_files import load_named
from .scene import Scene

__all__ = ["call_user_code", "load_scene_file"]


def load_scene_file(spec: str) -> Scene:
    """Load the scene ``NAME`` defined in a user's Python file, ``"path/to/file.py:NAME"``.

    ``NAME`` may be a :class:`Scene` or a function of no arguments returning one. Without
    ``:NAME`` the file must define exactly one :class:`Scene`
    (:func:`jaxsph._user_files.load_named`).
    """
    return load_named(spec, Scene, "scene")
