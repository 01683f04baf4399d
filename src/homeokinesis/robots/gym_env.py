"""Deprecated: moved to :mod:`homeokinesis.robots.gym` (the old path goes in 0.3)."""

from homeokinesis._moved import alias

alias(__name__, "homeokinesis.robots.gym")
