"""Robots: the bodies, MuJoCo bodies built with MjSpec and Gymnasium envs. They own every
simulator detail; each registers itself with one ``ROBOT`` entry
(:mod:`homeokinesis.worlds.registry`)."""

#: modules left here at their old paths (:mod:`homeokinesis._moved`): not bodies
MOVED = ("base", "registry", "world", "gym_env")
