"""Static arguments of compiled programs: configuration values JAX hashes into a cache key.

A hashable value is its own key. An unhashable one (a function built on the fly, a list, a
dataclass holding arrays) is wrapped in :class:`ByIdentity`, equal only to itself, so that the
same object hits the cache and a different object compiles its own program.
"""

from __future__ import annotations


class ByIdentity:
    """An unhashable object in a compiled program's key, compared by identity."""

    __slots__ = ("obj",)

    def __init__(self, obj):
        self.obj = obj

    def __hash__(self):
        return id(self.obj)

    def __eq__(self, other):
        return isinstance(other, ByIdentity) and other.obj is self.obj


def is_hashable(value) -> bool:
    """Whether ``hash(value)`` works."""
    try:
        hash(value)
    except TypeError:
        return False
    return True


def static(value):
    """``value`` as a static argument: itself where hashable, else :class:`ByIdentity`."""
    return value if is_hashable(value) else ByIdentity(value)


def unwrap(value):
    """The object behind :func:`static`."""
    return value.obj if isinstance(value, ByIdentity) else value
