"""Robots: MuJoCo bodies built with MjSpec. They own every simulator detail."""
