"""Worlds: what lies below the controllers, behind one interface (:mod:`.base`)."""

from homeokinesis.worlds.base import Body, World

__all__ = ["Body", "World"]
