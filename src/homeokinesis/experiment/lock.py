"""Deprecated: moved to :mod:`homeokinesis.storage.lock` (the old path goes in 0.3)."""

from homeokinesis._moved import alias

alias(__name__, "homeokinesis.storage.lock")
