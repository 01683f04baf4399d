"""The Sox controller class, its settings and the LpzRobots adapter.

See :mod:`homeokinesis.controllers.sox` for the rule, and its docstring for every quirk
of LpzRobots' Sox that is copied or declined.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from homeokinesis.config import param, validate
from homeokinesis.controllers.base import SETTING_LIMIT, KernelController
from homeokinesis.controllers.sox import kernel as K
from homeokinesis.controllers.sox.rule import SoxParams
from homeokinesis.errors import ConfigError

MAX_STEPS4 = K.BUFFER - 1  # s4avg and s4delay are at most buffer length - 1 = 9


@dataclass(frozen=True)
class SoxConfig:
    """Every setting of Sox, with LpzRobots' defaults."""

    rule: str = param("sox", "the learning rule", choices=("sox",))
    eps_c: float = param(0.1, "learning rate of the controller C, h (epsC)", ge=0.0)
    eps_a: float = param(0.1, "learning rate of the model A, S, b (epsA)", ge=0.0)
    sense: float = param(1.0, "sensitivity: eps = 2 sense mu o (C v) in the C, h update")
    # the bounds (SETTING_LIMIT) keep the step's products finite; at 1e308 they are not
    creativity: float = param(
        0.0,
        "the controller acts on x_smooth + creativity * v_avg",
        ge=-SETTING_LIMIT,
        le=SETTING_LIMIT,
    )
    harmony: float = param(
        0.0,
        "C learns towards v + harmony x, h gets harmony * mu",
        ge=-SETTING_LIMIT,
        le=SETTING_LIMIT,
    )
    causeaware: float | None = param(
        None,
        "weight of eta = pinv(A) xi in the model's target y_r + causeaware eta; "
        "unset: LpzRobots' default, 0.01 with extended_model, else 0",
    )
    pseudo: int = param(
        0,
        "inverse L+ of L: 0 pinv(L), 1 C^T(A^T L C^T)^-1 A^T, 2 A(A^T L A)^-1 A^T, 3 A(C L A)^-1 C",
        choices=(0, 1, 2, 3),
    )
    damping: float = param(
        1e-5,
        "pull of A to I, C to 1.2 I (cubic) and decay of S (x10) and b",
        ge=0.0,
        le=SETTING_LIMIT,
    )
    logarithmic: bool = param(False, "scale the C, h update by 0.1/(v.v + 0.001) (Logarithmic)")
    s4avg: int = param(
        1, "sensors are smoothed x_s += (x - x_s)/s4avg (exponential; 1: none)", ge=1, le=9
    )
    s4delay: int = param(1, "learning pairs X[tau] with X, Y of s4delay steps before", ge=1, le=9)
    extended_model: bool = param(
        True, "learn S of x' = A y + S x + b (if false S stays 0.05 I and is still used)"
    )
    factor_s: float = param(1.0, "S learns with eps_a * factor_s (factorS)")
    factor_b: float = param(1.0, "b learns with eps_a * factor_b (factorb)")
    factor_h: float = param(1.0, "h learns with eps_c * factor_h (factorh)")
    init_feedback_strength: float = param(1.0, "initial C = init_feedback_strength * I")
    clip_model: float = param(0.1, "each element of an A, S, b update is clipped to +-this", gt=0.0)
    clip_controller: float = param(
        0.05, "each element of a C, h update is clipped to +-this", gt=0.0, le=SETTING_LIMIT
    )
    skip_nonfinite: bool = param(
        False, "on NaN/Inf input hold the motors and count a skipped step instead of raising"
    )

    def __post_init__(self) -> None:
        validate(self)
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(f"{f.name} = {v!r} is not finite")

    @property
    def causeaware_value(self) -> float:
        """causeaware as used: the given value, else LpzRobots' default for the model."""
        if self.causeaware is not None:
            return self.causeaware
        return 0.01 if self.extended_model else 0.0

    def rule_params(self) -> SoxParams:
        """The numeric settings of :mod:`.rule`."""
        return SoxParams(
            eps_c=self.eps_c,
            eps_a=self.eps_a,
            sense=self.sense,
            creativity=self.creativity,
            harmony=self.harmony,
            causeaware=self.causeaware_value,
            pseudo=self.pseudo,
            damping=self.damping,
            logarithmic=self.logarithmic,
            s4avg=self.s4avg,
            s4delay=self.s4delay,
            extended_model=self.extended_model,
            factor_s=self.factor_s,
            factor_b=self.factor_b,
            factor_h=self.factor_h,
            clip_model=self.clip_model,
            clip_controller=self.clip_controller,
        )


def params_vector(cfg: SoxConfig) -> np.ndarray:
    """The float64 settings vector ``par`` of the kernel."""
    par = np.zeros(K.PAR_SIZE)
    par[K.P_EPS_C] = cfg.eps_c
    par[K.P_EPS_A] = cfg.eps_a
    par[K.P_SENSE] = cfg.sense
    par[K.P_CREATIVITY] = cfg.creativity
    par[K.P_HARMONY] = cfg.harmony
    par[K.P_CAUSEAWARE] = cfg.causeaware_value
    par[K.P_PSEUDO] = cfg.pseudo
    par[K.P_DAMPING] = cfg.damping
    par[K.P_LOG] = float(cfg.logarithmic)
    par[K.P_S4AVG] = cfg.s4avg
    par[K.P_S4DELAY] = cfg.s4delay
    par[K.P_EXTENDED] = float(cfg.extended_model)
    par[K.P_FACTOR_S] = cfg.factor_s
    par[K.P_FACTOR_B] = cfg.factor_b
    par[K.P_FACTOR_H] = cfg.factor_h
    par[K.P_CLIP_MODEL] = cfg.clip_model
    par[K.P_CLIP_CONTROLLER] = cfg.clip_controller
    par[K.P_SKIP_NONFINITE] = float(cfg.skip_nonfinite)
    return par


class Sox(KernelController):
    """Sox: y = tanh(C x + h), extended model x' = A y + S x + b ("The Playful Machine").

    Acts first, then learns from its ring buffers (from the 11th call on), exactly as
    LpzRobots' Sox. No randomness: ``seed`` is kept for the interface only.

    Args:
        n_sensors: n. n_motors: m.
        config: all settings; keyword overrides (``eps_c=...``) are applied on top.
        **overrides: any :class:`SoxConfig` field.

    Raises:
        ConfigError: an unknown or invalid setting, or bad dimensions.
    """

    rule = "sox"
    config_class = SoxConfig
    step_one = K.step_one
    wired_step = K.wired_step
    batch_step = K.batch_step
    batch_step_threads = K.batch_step_threads
    param_blocks: ClassVar[dict[str, Any]] = {
        "C": lambda n, m: (m, n),
        "h": lambda n, m: (m,),
        "A": lambda n, m: (n, m),
        "S": lambda n, m: (n, n),
        "b": lambda n, m: (n,),
    }
    stats_fields = K.STATS_FIELDS
    # used only to build the initial state; everything else is a rate, a weight or a
    # switch read at every step (s4avg is only a smoothing rate here, s4delay picks a
    # slot of the fixed-length buffers), so it may change at run time
    fixed_settings = frozenset({"init_feedback_strength"})
    # carried from step to step; the rest of buf is scratch, stats and the latest L
    state_blocks = ("C", "h", "A", "S", "b", "v_avg", "x_smooth", "X", "Y", "y")
    ist_t = K.I_T
    ist_skipped = K.I_SKIPPED
    ist_rejected = K.I_REJECTED
    ist_learned = K.I_LEARNED

    # ---- state -----------------------------------------------------------------------
    def _layout_for(self, cfg: SoxConfig) -> dict[str, tuple[int, int]]:
        return K.layout(self.n_sensors, self.n_motors)

    def _ist_size(self) -> int:
        return K.ist_size(self.n_sensors, self.n_motors)

    def _par_from_config(self, cfg: SoxConfig) -> np.ndarray:
        return params_vector(cfg)

    def _allocate(self, layout: dict[str, tuple[int, int]], ist_size: int) -> None:
        super()._allocate(layout, ist_size)
        self._ist[K.I_N] = self.n_sensors
        self._ist[K.I_M] = self.n_motors
        K.write_offsets(self._ist, layout)

    def _init_state(self) -> None:
        n, m = self.n_sensors, self.n_motors
        self._allocate(self._layout_for(self.config), self._ist_size())
        self._set_block("C", self.config.init_feedback_strength * np.eye(m, n), (m, n))
        self._set_block("A", np.eye(n, m), (n, m))
        self._set_block("S", 0.05 * np.eye(n), (n, n))

    def _fixed_ist_slots(self) -> list[int]:
        return [K.I_N, K.I_M, *range(K.I_OFF, K.I_PIV)]

    def _ist_ranges(self) -> list[tuple[int, int, int]]:
        # the row order of the latest LU factorisation: rows of a k x k matrix
        k = max(self.n_sensors, self.n_motors)
        return [(i, 0, k - 1) for i in range(K.I_PIV, K.I_PIV + k)]

    # ---- views -----------------------------------------------------------------------
    @property
    def C(self) -> np.ndarray:
        """(m, n) controller matrix, a read-only live view."""
        return self._view("C", (self.n_motors, self.n_sensors))

    @property
    def h(self) -> np.ndarray:
        """(m,) controller bias, a read-only live view."""
        return self._view("h", (self.n_motors,))

    @property
    def A(self) -> np.ndarray:
        """(n, m) model matrix, a read-only live view."""
        return self._view("A", (self.n_sensors, self.n_motors))

    @property
    def S(self) -> np.ndarray:
        """(n, n) sensor part of the extended model, a read-only live view."""
        return self._view("S", (self.n_sensors, self.n_sensors))

    @property
    def b(self) -> np.ndarray:
        """(n,) model bias, a read-only live view."""
        return self._view("b", (self.n_sensors,))

    @property
    def v_avg(self) -> np.ndarray:
        """(n,) running mean of the shift v (used by creativity), a read-only live view."""
        return self._view("v_avg", (self.n_sensors,))

    @property
    def L(self) -> np.ndarray:
        """(n, n) the Jacobian of the latest learning step (0 before), a read-only view."""
        return self._view("L", (self.n_sensors, self.n_sensors))

    @property
    def learned_steps(self) -> int:
        """Learning steps applied."""
        return int(self._ist[K.I_LEARNED])

    def set_sent_motors(self, y_sent: np.ndarray) -> None:
        """Record the motors actually sent at the last step (e.g. with motor noise).

        They replace that step's slot of the motor buffer Y. In Sox only the model
        error xi = x' - (A y_c + b + S x) reads Y (y_c = Y[tau - s4delay]); the model
        learns towards the recomputed y_r + causeaware eta, not towards y_c.
        """
        y_sent, t = self._sent_motors(y_sent)
        off = self._layout["Y"][0] + ((t - 1) % K.BUFFER) * self.n_motors
        self._buf[off : off + self.n_motors] = y_sent

    def inspect(self) -> dict[str, Any]:
        out = super().inspect()
        out["skipped_steps"] = self.skipped_steps
        out["rejected_updates"] = self.rejected_updates
        out["learned_steps"] = self.learned_steps
        out["causeaware"] = self.config.causeaware_value
        out["v_avg"] = self.v_avg.copy()
        out["L"] = self.L.copy()
        return out


# ---- LpzRobots -----------------------------------------------------------------------------
_LPZ_PARAMS = {
    "epsC": "eps_c",
    "epsA": "eps_a",
    "sense": "sense",
    "creativity": "creativity",
    "harmony": "harmony",
    "causeaware": "causeaware",
    "pseudo": "pseudo",
    "damping": "damping",
    "Logarithmic": "logarithmic",
    "s4avg": "s4avg",
    "s4delay": "s4delay",
    "factorS": "factor_s",
    "factorb": "factor_b",
    "factorh": "factor_h",
}
_LPZ_CONF = (
    "initFeedbackStrength",
    "useExtendedModel",
    "useTeaching",
    "steps4Averaging",
    "steps4Delay",
    "someInternalParams",
    "onlyMainParameters",
    "factorS",
    "factorb",
    "factorh",
    "buffersize",
    "gamma_teaching",
)
_LPZ_BOOL = {
    "Logarithmic",
    "useExtendedModel",
    "useTeaching",
    "someInternalParams",
    "onlyMainParameters",
}
_LPZ_INT = {"pseudo", "s4avg", "s4delay", "steps4Averaging", "steps4Delay", "buffersize"}


def _lpz_value(kind: str, name: str, value: Any) -> Any:
    """An LpzRobots value as bool, int or float (its Configurable stores numbers)."""
    if name in _LPZ_BOOL:
        if isinstance(value, bool):
            return value
        if isinstance(value, int | float) and value in (0, 1):
            return bool(value)
        raise ConfigError(f"Sox {kind} {name} = {value!r}: expected true or false")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"Sox {kind} {name} = {value!r}: expected a number")
    if not math.isfinite(value):
        raise ConfigError(f"Sox {kind} {name} = {value!r} is not finite")
    if name in _LPZ_INT:
        if value != int(value):
            raise ConfigError(f"Sox {kind} {name} = {value!r}: expected an integer")
        return int(value)
    return float(value)


def _clamp_steps(v: int) -> int:
    """LpzRobots clamps s4avg and s4delay to [1, buffersize - 1] where it uses them."""
    return min(max(v, 1), MAX_STEPS4)


def adapter(
    n_sensors: int, n_motors: int, params: dict[str, Any], conf: dict[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(our settings, constructor keywords) of an LpzRobots Sox.

    Args:
        params: its registered parameters by name (epsC, epsA, sense, creativity,
            harmony, causeaware, pseudo, damping, Logarithmic; and s4avg, s4delay,
            factorS, factorb, factorh when onlyMainParameters is false). They override
            the conf fields of the same meaning.
        conf: its SoxConf fields (initFeedbackStrength, useExtendedModel, useTeaching,
            steps4Averaging, steps4Delay, someInternalParams, onlyMainParameters,
            factorS, factorb, factorh, buffersize, gamma_teaching).

    Raises:
        ConfigError: an unknown name (listing the known ones), or a value we cannot
            honour (useTeaching true, buffersize other than 10).
    """
    for kind, given, known in (("parameter", params, _LPZ_PARAMS), ("conf field", conf, _LPZ_CONF)):
        for name in given:
            if name not in known:
                raise ConfigError(f"unknown Sox {kind} {name!r}; known: {', '.join(known)}")
    c = {k: _lpz_value("conf field", k, v) for k, v in conf.items()}
    p = {k: _lpz_value("parameter", k, v) for k, v in params.items()}
    if c.get("useTeaching", False):
        raise ConfigError(
            "Sox conf field useTeaching = true: teaching (setMotorTeaching/"
            "setSensorTeaching) is not implemented; use useTeaching = false"
        )
    if c.get("buffersize", K.BUFFER) != K.BUFFER:
        raise ConfigError(
            f"Sox conf field buffersize = {c['buffersize']}: only {K.BUFFER} is supported "
            "(the buffers' length, which also sets when learning starts)"
        )
    settings: dict[str, Any] = {}
    if "initFeedbackStrength" in c:
        settings["init_feedback_strength"] = c["initFeedbackStrength"]
    if "useExtendedModel" in c:
        settings["extended_model"] = c["useExtendedModel"]
    if "steps4Averaging" in c:
        settings["s4avg"] = _clamp_steps(c["steps4Averaging"])
    if "steps4Delay" in c:
        settings["s4delay"] = _clamp_steps(c["steps4Delay"])
    for name in ("factorS", "factorb", "factorh"):
        if name in c:
            settings[_LPZ_PARAMS[name]] = c[name]
    for name, value in p.items():
        if name in ("s4avg", "s4delay"):
            value = _clamp_steps(value)
        settings[_LPZ_PARAMS[name]] = value
    return settings, {}


LPZROBOTS = {"Sox": adapter}
