"""Deprecated: moved to :mod:`homeokinesis.run.progress` (the old path goes in 0.3)."""

from homeokinesis._moved import alias

alias(__name__, "homeokinesis.run.progress")
