"""Scenes: the registry of built-in test cases, a user's own scenes from files, exact solutions,
and the stability study's adversarial scenes (:mod:`jaxsph.scenes.adversarial`)."""

from __future__ import annotations

from .._errors import JaxsphError
from .._user_files import is_file_spec
from .builtin import SCENES, bump, flat, shock_position, step_topography
from .files import call_user_code, load_scene_file
from .scene import KINDS, Scene, exact_rest_depth


def get_scene(name) -> Scene:
    """A :class:`Scene`: itself, a registered name, or ``"path/to/file.py:NAME"`` (see
    :func:`load_scene_file`)."""
    if isinstance(name, Scene):
        return name
    if is_file_spec(name):
        return load_scene_file(name)
    if not isinstance(name, str):
        hint = " (a Problem is run with jaxsph.run(problem))" if type(name).__name__ == "Problem" else ""
        raise JaxsphError(f"a scene is a name, a Scene or 'path/to/file.py:NAME', not a "
                          f"{type(name).__name__}{hint}; choose one of: {', '.join(SCENES)}")
    try:
        return SCENES[name]
    except (KeyError, TypeError):
        raise JaxsphError(f"unknown scene {name!r}; choose one of: {', '.join(SCENES)} "
                          "(or path/to/file.py:NAME)") from None


__all__ = ["KINDS", "SCENES", "Scene", "bump", "call_user_code", "exact_rest_depth", "flat", "get_scene",
           "load_scene_file", "shock_position", "step_topography"]
