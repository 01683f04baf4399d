"""Behaviour metrics and plots, computed from files on disk."""
