"""LpzRobots' InvertNChannelController (the 2006 paper's rule) as our Homeokinetic settings.

:func:`adapter` maps the C++ controller's parameters and configuration (names exactly as
LpzRobots registers them) to :class:`~homeokinesis.controllers.homeokinetic.
HomeokineticConfig` settings. Written from the description of the rule in
``tests/controllers/golden/README.md`` (no LpzRobots code).

What the C++ does, and what it becomes here:

- C = A = I, h = 0 (n = m)                      -> ``init="identity"``, ``init_a_gain=1``
- eps, eps * factor_a                           -> ``eps_c``, ``eps_a``
- every update clipped to +-0.1                 -> ``clip_c = clip_h = clip_a = 0.1``
- act first, then learn                         -> ``order="act-learn"``
- learns from the 11th call (ring buffer of 10) -> ``learn_after = buffersize``
- s4delay                                       -> ``s4delay`` (must be < buffersize)
- damping_c                                     -> ``damping``
- E = |L^-1 xi|^2, the unregularised inverse    -> ``solve="exact"``

The one intended difference: the C++ takes the gradient of E by forward differences
with step ``delta`` (each element of C and h perturbed by delta in turn); ours is the
exact gradient, so ``delta`` is accepted and not used. The two agree to O(delta): the
forward-difference truncation error (tests/controllers/test_invertnchannel_golden.py
measures it on the golden trajectories). With damping_c != 0 the C++ also damps with
the perturbed value C_ij + delta, ours with C_ij: the same O(delta) difference.

Refused with a :class:`~homeokinesis.errors.ConfigError` naming the parameter, because
we cannot honour them: desens != 0 (the desensitisation term mixed into E), rho,
epsilon_it or number_it != 0 (their iterative variants), update_only_1 true, s4avg != 1
(the C++ learns from the raw delayed sensor vector and averages over a zero-filled
buffer at start; we learn from the averaged one), n != m, and any unknown name.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from homeokinesis.errors import ConfigError

CONTROLLER = "InvertNChannelController"

PARAM_DEFAULTS: dict[str, float] = {
    "eps": 0.3,
    "factor_a": 1.0,
    "delta": 0.01,
    "s4delay": 1,
    "s4avg": 1,
    "desens": 0.0,
    "damping_c": 0.0,
    "rho": 0.0,
    "epsilon_it": 0.0,
    "number_it": 0,
}
"""The parameters the C++ constructor registers, with its defaults."""

CONF_DEFAULTS: dict[str, Any] = {"buffersize": 10, "update_only_1": False}
"""Its constructor arguments (the buffer length as most LpzRobots setups build it)."""

UPDATE_CLIP = 0.1
"""The C++ clips every element of the h, C and A updates to +-0.1."""


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{CONTROLLER}.{name}: expected a finite number, got {value!r}")
    return float(value)


def _integer(name: str, value: Any, low: int) -> int:
    number = _number(name, value)
    if number != int(number) or number < low:
        raise ConfigError(f"{CONTROLLER}.{name} = {value!r}: expected an integer >= {low}")
    return int(number)


def _unknown(kind: str, given: Mapping[str, Any], known: Mapping[str, Any]) -> None:
    for name in given:
        if name not in known:
            raise ConfigError(
                f"{CONTROLLER}: unknown {kind} {name!r}; valid {kind}s: {', '.join(known)}"
            )


def _cannot(name: str, value: Any, why: str) -> ConfigError:
    return ConfigError(f"{CONTROLLER}.{name} = {value!r} cannot be honoured: {why}")


def adapter(
    n_sensors: int, n_motors: int, params: Mapping[str, Any], conf: Mapping[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Our Homeokinetic settings for an InvertNChannelController setup.

    Args:
        n_sensors, n_motors: dimensions (the C++ controller needs n = m).
        params: its parameters by name (eps, factor_a, delta, s4delay, s4avg, desens,
            damping_c, rho, epsilon_it, number_it); missing ones take the C++ defaults.
        conf: its construction arguments (buffersize, update_only_1).

    Returns:
        (settings for HomeokineticConfig, keyword arguments of the constructor).

    Raises:
        ConfigError: an unknown name, a malformed value or one we cannot honour, naming it.
    """
    _unknown("parameter", params, PARAM_DEFAULTS)
    _unknown("conf field", conf, CONF_DEFAULTS)
    p = {**PARAM_DEFAULTS, **params}
    c = {**CONF_DEFAULTS, **conf}

    eps = _number("eps", p["eps"])
    factor_a = _number("factor_a", p["factor_a"])
    delta = _number("delta", p["delta"])
    damping_c = _number("damping_c", p["damping_c"])
    for name, value in (("eps", eps), ("factor_a", factor_a), ("damping_c", damping_c)):
        if value < 0:
            raise ConfigError(f"{CONTROLLER}.{name} = {value!r} is out of range; it must be >= 0")
    if not delta > 0:
        raise ConfigError(f"{CONTROLLER}.delta = {delta!r} is out of range; it must be > 0")
    buffersize = _integer("buffersize", c["buffersize"], 2)
    s4delay = _integer("s4delay", p["s4delay"], 1)
    s4avg = _integer("s4avg", p["s4avg"], 1)
    if s4delay >= buffersize:
        raise _cannot("s4delay", p["s4delay"], f"it must be below the buffer length {buffersize}")
    if s4avg != 1:
        raise _cannot(
            "s4avg",
            p["s4avg"],
            "the C++ learns from the raw delayed sensors and averages over a zero-filled "
            "buffer at start, ours from the averaged ones; only s4avg = 1 is the same",
        )
    for name in ("desens", "rho", "epsilon_it"):
        if _number(name, p[name]) != 0:
            raise _cannot(name, p[name], "only 0 is supported (the plain rule of the paper)")
    if _integer("number_it", p["number_it"], 0) != 0:
        raise _cannot("number_it", p["number_it"], "only 0 is supported (no iterations)")
    if not isinstance(c["update_only_1"], bool):
        raise ConfigError(
            f"{CONTROLLER}.update_only_1: expected true or false, got {c['update_only_1']!r}"
        )
    if c["update_only_1"]:
        raise _cannot("update_only_1", True, "we update every channel")
    if n_sensors != n_motors:
        raise _cannot(
            "n_sensors, n_motors", (n_sensors, n_motors), "the C++ controller needs n = m"
        )

    settings = {
        "init": "identity",
        "init_a_gain": 1.0,
        "eps_c": eps,
        "eps_a": eps * factor_a,
        "clip_c": UPDATE_CLIP,
        "clip_h": UPDATE_CLIP,
        "clip_a": UPDATE_CLIP,
        "damping": damping_c,
        "s4delay": s4delay,
        "s4avg": s4avg,
        "order": "act-learn",
        "learn_after": buffersize,
        "solve": "exact",
        "error_scaling": "none",
        "model_bias": False,
    }
    return settings, {}


LPZROBOTS = {CONTROLLER: adapter}
"""For the rule registry: ``Rule(..., lpzrobots=lpz_invertnchannel.LPZROBOTS)``."""
