"""DEP, differential extrinsic plasticity (Der & Martius, PNAS 2015), in two variants.

DEP learns the controller matrix from the product of sensor *velocities*: with the model
A (n x m, sensors from motors; its transpose serves as the inverse model),

    C_update <- C_update + urate (A^T chi v^T - C_update),   chi = dx_t,  v = dx_{t-timedist}

then normalises C and acts with y = tanh(C x + h). The arithmetic is in :mod:`.rule`
(equations in its docstring), compiled in :mod:`.kernel`.

Variant "lpzrobots" (default): LpzRobots' C++ class DEP (selforg/controller/dep.cpp) as
``tests/controllers/golden/README.md`` describes it, step for step, matched against its
golden trajectories. Variant "deprl": DEP as DEP-RL's code runs it
(``docs/deprl-dep-reference.md``), matched against trajectories of that code: C is a
plain sum over a window of tau steps, q = C x is l2-normalised before tanh(kappa q + h),
the fixed model is M = -I.

Settings of variant "lpzrobots" (LpzRobots' names, snake_case; its name in brackets)
    urate 0.1 [urate]            update rate of C_update
    synboost 5 [synboost]        gain: rows of C A get norm 0.3 synboost (indnorm 1)
    indnorm 1 [indnorm]          1: per motor row; 0: global, clipped to +-5; other: none
    regularization 12 [regularization]   r = 10^-regularization in the normalisations
    timedist 1 [timedist]        real; v = X[int(t - timedist)] - X[int(t - timedist - 1)]
    eps_h 0.1 [epsh]             bias rate; negative: h is held at 0
    eps_a 0 [epsA]               model learning rate (0: A stays as initialised)
    s4avg 1 [s4avg]              exponential smoothing of x with factor 1/s4avg
    s4delay 1 [s4delay]          delay of the model update's motor velocity (1: none)
    learning_rule norm [learningrule 0 = DEPNormRule]; "plain" [learningrule 1 = DEPRule]
    init_feedback_strength 0 [conf.initFeedbackStrength]  C_update starts at this times I
    init_model True [conf.initModel]   A = identity (two stacked if n >= 2m), else A = 0
Settings of variant "deprl" (DEP-RL's names; defaults of its default_agents.json)
    kappa 100                    gain in y = tanh(kappa q/(|q| + r) + h)
    tau 20                       window of the sum forming C, steps
    bias_rate 2e-5               bias rate; negative: h is held at 0
    time_dist 5                  integer steps from v to chi
    s4avg 2                      exponential smoothing of x with factor 1/s4avg
    buffer_size 200              length of the buffer of smoothed sensors (>= tau + time_dist)
    regularization 32            r = 10^-regularization in every norm's denominator
    normalization independent    independent (a factor per row of R = C M^T), global or none
    independent_axis columns     the factor of row j of R scales column j of C (the code);
                                 rows: row j (an option, not what DEP-RL runs)
    global_scope member          global: each controller's own |R|; batch: one |R| over all
                                 members of a Batched (the code's batch of environments)
    model negative-identity      M = -I (muscles shorten when activated), or identity
    (:func:`deprl_settings` turns a DEP entry of DEP-RL's parameter files into these.)
Both: skip_nonfinite False. s4avg and regularization default to the variant's value; the
settings of the other variant must stay at their defaults (they would do nothing).

LpzRobots quirks kept (each is what the C++ does; the golden trajectories need them):
- The effective rule is DEPNormRule (learningrule 0): getDefaultConf names DEPRule, but
  the constructor registers ``learningrule`` with default 0 over conf.learningRule, so
  the parameter wins, also over a conf value (:func:`lpzrobots_dep` does the same).
- Learn first, then act: this step's C and h act on this step's x. The A update comes
  after the action (it uses this step's Y).
- Rings of 150 vectors; a negative index reads slot 0 (it does not wrap): at t = 0
  chi = 0, and v = 0 at t <= 1, so with C_update = 0 the first two outputs are tanh(h).
- timedist is real and the ring index int(t - timedist) truncates it (toward zero).
- DEPNormRule divides chi by |chi| + 0.001 (not |chi|): small velocities stay small.
- "independent": normmot_i = 0.3 synboost / (|row i of C_update A| + r); a zero row stays
  zero with normmot ~ 1e12 (at r = 1e-12). normmot is left as it was under the other
  normalisations. "global" clips C to +-5 afterwards.
- h <- h - (clip_0.05(eps_h Y[t-1]) + 0.001 h), with the motors of the previous step;
  a negative epsh sets h to 0 instead.
- Model update: A += clip_0.05(xdot (ydot - A^T xdot)^T eps_a) with xdot = X[t] - X[t-1],
  ydot = Y[int(t - e - timedist)] - Y[int(t - timedist - 1 - e)], e = s4delay - 1.
- x_smooth starts at 0; s4avg <= 1 gives x itself. The README's "as in Sox" could be read
  as Sox's clamp of s4avg to [1, 9]; DEP's C++ has no such clamp (its parameter range is
  1..149), so neither do we.
- C starts at 0, not at the normalised C_update (init_feedback_strength only scales C_update).
- A for n >= 2m is eye(n//2, m) stacked twice ("delay sensors": x and its delayed copy).
- S (the sensor branch of the model) is never learned and stays 0, so chi has no S term.
LpzRobots behaviour declined (and why):
- epsC and damping are registered by the C++ but never used: accepted, they change nothing.
  So are conf steps4Averaging, steps4Delay (DEP reads its own s4avg, s4delay
  parameters), factorS, factorh, useExtendedModel, calcEigenvalues and evinterval (only
  diagnostics), and learningRuleName.
- learningrule 2-4 (DHLRule, HLwFB, HLPlain) are not described: a ConfigError.
- The C++ clips s4delay to [1, 149] in place when the model learns; the adapter clips it
  once, our own setting refuses values outside.
- buffersize is a constant 150 in the C++: any other value is a ConfigError. A negative
  timedist, or one (with s4delay) reaching past the ring, would read slots that are not
  the past: refused.
- For odd n >= 2m the C++ builds an (n-1)-row A that does not fit its own products; we
  complete it with a zero last row.
- A learning step whose result is not finite (only with absurd inputs) is not applied
  and is counted (``rejected_updates``); the C++ would carry the NaN/Inf on.
- Subnormal numbers are stored as 0 (in C_update, C, h, A, x_smooth, y). Under an exactly
  constant input C_update and h decay geometrically; in the C++ they end in subnormal
  values that never decay further (0.1 times the smallest subnormal rounds back to it)
  and make every step about 10 times slower. Nothing above 2.2e-308 changes.
- ``norming`` (a logged running mean of the global norm) and the eigenvalue diagnostics
  are not kept; restore() in the C++ resets t, our load continues bit for bit.

DEP-RL behaviour (variant "deprl"), kept and decided. Matched against trajectories of
DEP-RL's own code (deprl 0.5.0, run in float64; ``tests/controllers/golden/deprl.jsonl``)
to 1e-9 (measured: 1.2e-13 at most):
- The buffer holds the first m smoothed sensors: DEP-RL cuts its observation to the
  action dimension. n > m is allowed (sensors m..n-1 are ignored: C and M have zero
  columns there); n < m is a ConfigError (no sensor for some motor).
- Learning starts once the buffer holds more than 2 + time_dist vectors; before, C = 0,
  h = 0 and y = 0. The window s = 2 .. min(t - time_dist, tau) - 1 is bounded by the step
  counter t (steps taken before this one), not by the buffer's length: at t = 2 +
  time_dist the step learns (the bias moves) with C = 0. The sum leaves out the newest
  velocity. buffer_size < tau + time_dist is a ConfigError (DEP-RL's code raises an
  IndexError once its window outgrows the buffer).
- "independent" (DEP-RL's code, its published results): f_j = kappa / (|R_j| + r) for
  row j of R = C M^T scales COLUMN j of C (its einsum broadcasts over the last axis).
  ``independent_axis = "rows"`` scales row j instead, the row-wise reading (and
  LpzRobots' form); for m >= 2 it moves the motors by O(1). For m = 1 both agree.
- "global": kappa C / (|R| + r). DEP-RL steps a batch of environments as one tensor and
  takes |R| over the whole batch, so its environments share one scale. Ours takes each
  controller's own |R| (``global_scope = "member"``, the default: a controller does not
  depend on others run beside it); ``"batch"`` takes it over all members of a Batched,
  as the code does (a single controller is a batch of one). Since q is l2-normalised,
  the two give the same y to rounding (9e-16 on the recorded batch); only C's scale
  differs, by (|R_all| + r) / (|R_b| + r) per member.
- q = C x is divided by |q| + r (r = 10^-regularization, as in every norm here); q = 0
  (no learning yet) gives y = tanh(h). The "max" and "none" q-normalisations raise
  inside DEP-RL and are not offered.
- The smoothing takes x itself at the first step, then x_s += (x - x_s)/s4avg. The
  reference text says "as in LpzRobots" (which starts from x_s = 0); DEP-RL's code skips
  the average at its step 0, and we follow the code: a start from 0 would put a spurious
  velocity x/s4avg into C.
- DEP-RL keeps its buffer across episode resets (a reset's jump enters C for tau steps).
  This controller has no reset: make a new one for a fresh start.
- float64 throughout. DEP-RL computes in float32 (its module sets torch's default dtype
  and casts the observation): on the recorded inputs its float32 run differs from its own
  float64 run by up to 7e-4 in y in closed loop and 0.035 with sensors that barely move,
  so no float64 port matches the shipped float32 run to 1e-9. y is clipped to [-1, 1]
  after tanh, a no-op kept for fidelity. M is +-I only (``model``). Non-finite learning
  steps and subnormals are handled as in the LpzRobots variant.

Order of operations: the kernel rounds as the C++ does (chi times 1/(|chi| + 0.001),
x_smooth + (x - x_smooth) (1/s4avg), h - (clip + 0.001 h), C_update (synboost/(|C A| + r)));
it reproduces the golden trajectories bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from homeokinesis.config import param, validate
from homeokinesis.controllers.base import SETTING_LIMIT, KernelController, check_dims
from homeokinesis.controllers.dep import kernel as K
from homeokinesis.controllers.dep.rule import deprl_model, initial_model
from homeokinesis.errors import ConfigError

VARIANTS = ("lpzrobots", "deprl")
NORMALIZATIONS = ("independent", "global", "none")
INDEPENDENT_AXES = ("columns", "rows")
GLOBAL_SCOPES = ("member", "batch")
LEARNING_RULES = ("norm", "plain")
MODELS = ("negative-identity", "identity")

VARIANT_DEFAULTS: dict[str, dict[str, Any]] = {
    "lpzrobots": {"s4avg": 1, "regularization": 12.0},
    "deprl": {"s4avg": 2, "regularization": 32.0},
}
LPZ_ONLY = (
    "urate",
    "synboost",
    "indnorm",
    "timedist",
    "eps_h",
    "eps_a",
    "s4delay",
    "learning_rule",
    "init_feedback_strength",
    "init_model",
)
DEPRL_ONLY = (
    "kappa",
    "tau",
    "bias_rate",
    "time_dist",
    "buffer_size",
    "normalization",
    "independent_axis",
    "global_scope",
    "model",
)


def _indnorm_code(indnorm: int) -> int:
    """The kernel's normalisation code of LpzRobots' indnorm: 1, 0, anything else."""
    return K.NORM_CODES["independent" if indnorm == 1 else "global" if indnorm == 0 else "none"]


@dataclass(frozen=True)
class DEPConfig:
    """Every setting of DEP, with its default (the module docstring has both variants).

    Each variant's settings carry its source's names (snake_case): LpzRobots' for
    "lpzrobots", DEP-RL's for "deprl"; s4avg and regularization, in both, default to the
    variant's value. A setting of the other variant must stay at its default.
    """

    rule: str = param("dep", "the learning rule", choices=("dep",))
    variant: str = param(
        "lpzrobots",
        "lpzrobots: LpzRobots' DEP (C_update with urate); deprl: DEP-RL's (window sum, M = -I)",
        choices=VARIANTS,
    )
    # ---- both variants
    s4avg: int | None = param(
        None,
        "exponential smoothing of the sensors, factor 1/s4avg (1: none); default: the "
        "variant's (lpzrobots 1, deprl 2)",
        ge=1,
    )
    regularization: float | None = param(
        None,
        "10^-regularization regularises the norms of C (and, deprl, of q = C x); "
        "default: the variant's (lpzrobots 12, deprl 32)",
        ge=0.0,
        le=300.0,
    )
    skip_nonfinite: bool = param(
        False, "on NaN/Inf input hold the motors and count a skipped step instead of raising"
    )
    # ---- variant lpzrobots (LpzRobots' names)
    urate: float = param(0.1, "lpzrobots: update rate of C_update towards mu v^T", ge=0.0)
    # the bounds (SETTING_LIMIT) keep the normalised C finite; at 1e308 it is not
    synboost: float = param(5.0, "lpzrobots: gain of the normalised C", ge=0.0, le=SETTING_LIMIT)
    indnorm: int = param(
        1,
        "lpzrobots: normalisation of C: 1 per motor row (rows of C A get norm 0.3 "
        "synboost), 0 global (|C A| = synboost, clipped to +-5), any other value none",
    )
    timedist: float = param(
        1.0,
        "lpzrobots: steps from v to chi, real: v = X[int(t - timedist)] - X[int(t - timedist - 1)]",
        ge=0.0,
        le=148.0,
    )
    eps_h: float = param(0.1, "lpzrobots: learning rate of the bias h (negative: h = 0)")
    eps_a: float = param(0.0, "lpzrobots: learning rate of the model A (0: fixed)")
    s4delay: int = param(1, "lpzrobots: delay of the model update (1: none)", ge=1, le=149)
    learning_rule: str = param(
        "norm",
        "lpzrobots: norm (DEPNormRule, chi/(|chi|+0.001), learningrule 0) or plain "
        "(DEPRule, learningrule 1)",
        choices=LEARNING_RULES,
    )
    init_feedback_strength: float = param(
        0.0, "lpzrobots: initial C_update = init_feedback_strength * I"
    )
    init_model: bool = param(True, "lpzrobots: A = identity (two stacked if n >= 2m); False: A = 0")
    # ---- variant deprl (DEP-RL's names)
    kappa: float = param(
        100.0, "deprl: gain in y = tanh(kappa q/|q| + h)", gt=0.0, le=SETTING_LIMIT
    )
    tau: int = param(
        20, "deprl: window of the sum forming C, steps (buffer_size >= tau + time_dist)", ge=3
    )
    bias_rate: float = param(2e-5, "deprl: learning rate of the bias h (negative: h = 0)")
    time_dist: int = param(5, "deprl: steps from v to chi", ge=0, le=1_000_000)
    buffer_size: int = param(
        200, "deprl: length of the buffer of smoothed sensors", ge=3, le=1_000_000
    )
    normalization: str = param(
        "independent",
        "deprl: normalisation of C with R = C M^T: independent (a factor per row of R), "
        "global (one factor, the norm of R) or none",
        choices=NORMALIZATIONS,
    )
    independent_axis: str = param(
        "columns",
        "deprl independent: the factor kappa/(|R_j| + 10^-regularization) of row j of R "
        "scales column j of C (columns: DEP-RL's code, its published results) or row j "
        "(rows, as LpzRobots normalises)",
        choices=INDEPENDENT_AXES,
    )
    global_scope: str = param(
        "member",
        "deprl global: the norm of each controller's R (member), or of all members' at "
        "once in a Batched (batch: DEP-RL's code, whose environments share one norm)",
        choices=GLOBAL_SCOPES,
    )
    model: str = param("negative-identity", "deprl: M = -I (muscles shorten) or +I", choices=MODELS)

    def __post_init__(self) -> None:
        validate(self)
        for key, value in VARIANT_DEFAULTS[self.variant].items():
            if getattr(self, key) is None:
                object.__setattr__(self, key, value)
        validate(self)
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(f"{f.name} = {v!r} is not finite")
        other, other_name = (
            (DEPRL_ONLY, "deprl") if self.variant == "lpzrobots" else (LPZ_ONLY, "lpzrobots")
        )
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        for key in other:
            if getattr(self, key) != defaults[key]:
                raise ConfigError(
                    f"{key} = {getattr(self, key)!r} is a setting of variant {other_name!r}; "
                    f"variant {self.variant!r} does not use it (leave it at "
                    f"{defaults[key]!r} or set variant = {other_name!r})"
                )
        if self.variant == "lpzrobots":
            if self.eps_a != 0 and self.timedist + self.s4delay > 149:
                raise ConfigError(
                    f"timedist + s4delay = {self.timedist + self.s4delay} reaches past the "
                    "ring of 150 steps; it must be <= 149 while eps_a != 0"
                )
        elif self.buffer_size < self.tau + self.time_dist:
            raise ConfigError(
                f"buffer_size = {self.buffer_size} is shorter than tau + time_dist = "
                f"{self.tau + self.time_dist}, how far back DEP-RL's window reads (its code "
                "raises an IndexError then); raise buffer_size or lower tau or time_dist"
            )


class DEP(KernelController):
    """DEP, y = tanh(C x + h) with C learned from sensor velocities.

    Args:
        n_sensors: n, length of the sensor vector (variant "deprl": n >= m, it reads the
            first m).
        n_motors: m, length of the motor vector.
        config: all settings; keyword overrides (``urate=...``) are applied on top.
        seed: kept for the common interface; DEP draws nothing.
        **overrides: any :class:`DEPConfig` field.

    ``params()`` gives read-only live views: C (m, n) the acting, normalised matrix;
    C_update (m, n) the one before normalisation (LpzRobots' C_update; DEP-RL's C, the
    window sum); h (m,); variant "lpzrobots": A (n, m), the model, whose transpose is the
    inverse model in mu = A^T chi (no separate M is stored), and normmot (m,);
    variant "deprl": M (m, n), DEP-RL's fixed inverse model (sensor velocities to motor
    space, -I). Stats: chi_norm (|dx| before DEPNormRule's scaling), v_norm, C_norm,
    C_update_norm (Frobenius norms after the update), and for "deprl" q_norm (|C x|);
    all 0 before the first learning step.

    Raises:
        ConfigError: an unknown or invalid setting, or bad dimensions.
    """

    rule = "dep"
    config_class = DEPConfig
    step_one = K.step_one
    wired_step = K.wired_step
    batch_step = K.batch_step
    batch_step_threads = K.batch_step_threads
    fixed_settings = frozenset(
        {"variant", "buffer_size", "init_feedback_strength", "init_model", "model"}
    )
    ist_t = K.I_T
    ist_skipped = K.I_SKIPPED
    ist_rejected = K.I_REJECTED
    ist_learned = K.I_LEARNED
    param_blocks: ClassVar[dict[str, Any]] = {}
    # carried from step to step, of either variant; the rest of buf is scratch and stats
    state_blocks = (
        *("C", "C_update", "h", "A", "M", "normmot"),
        *("x_smooth", "X", "dX", "Y", "y", "y_prev"),
    )

    # ---- state -----------------------------------------------------------------------
    def _layout_for(self, cfg: DEPConfig) -> dict[str, tuple[int, int]]:
        n, m = self.n_sensors, self.n_motors
        if cfg.variant == "deprl":
            if n < m:
                raise ConfigError(
                    f"variant 'deprl' needs a sensor per motor: n_sensors = {n} < n_motors = "
                    f"{m} (it reads the first n_motors sensors)"
                )
            return K.deprl_layout(n, m, cfg.buffer_size)
        return K.lpz_layout(n, m)

    def _ist_size(self) -> int:
        return K.IST_SIZE

    def _par_from_config(self, cfg: DEPConfig) -> np.ndarray:
        par = np.zeros(K.PAR_SIZE)
        deprl = cfg.variant == "deprl"
        par[K.P_RATE] = cfg.urate
        par[K.P_GAIN] = cfg.kappa if deprl else cfg.synboost
        par[K.P_NORM] = K.NORM_CODES[cfg.normalization] if deprl else _indnorm_code(cfg.indnorm)
        par[K.P_REG] = 10.0 ** -float(cfg.regularization)
        par[K.P_TIMEDIST] = cfg.time_dist if deprl else cfg.timedist
        par[K.P_BIAS] = cfg.bias_rate if deprl else cfg.eps_h
        par[K.P_EPS_A] = cfg.eps_a
        par[K.P_S4AVG] = cfg.s4avg
        par[K.P_S4DELAY] = cfg.s4delay
        par[K.P_RULE] = K.RULE_CODES[cfg.learning_rule]
        par[K.P_TAU] = cfg.tau
        par[K.P_SIGN] = -1.0 if cfg.model == "negative-identity" else 1.0
        par[K.P_AXIS] = K.AXIS_CODES[cfg.independent_axis]
        par[K.P_SCOPE] = K.SCOPE_CODES[cfg.global_scope]
        return par

    def _allocate(self, layout: dict[str, tuple[int, int]], ist_size: int) -> None:
        super()._allocate(layout, ist_size)
        cfg = self.config
        ist = self._ist
        ist[K.I_N], ist[K.I_M] = self.n_sensors, self.n_motors
        deprl = cfg.variant == "deprl"
        ist[K.I_VARIANT] = K.VARIANT_DEPRL if deprl else K.VARIANT_LPZROBOTS
        ist[K.I_BUFSIZE] = cfg.buffer_size if deprl else K.RING
        ist[K.I_SKIP_NONFINITE] = int(cfg.skip_nonfinite)
        K.write_layout(ist, layout)
        mn = lambda n, m: (m, n)  # noqa: E731
        blocks: dict[str, Any] = {"C": mn, "C_update": mn, "h": lambda n, m: (m,)}
        if deprl:
            blocks["M"] = mn
            self.stats_fields = K.DEPRL_STATS
        else:
            blocks["A"] = lambda n, m: (n, m)
            blocks["normmot"] = lambda n, m: (m,)
            self.stats_fields = K.LPZ_STATS
        self.param_blocks = blocks

    def _fixed_ist_slots(self) -> list[int]:
        return [
            K.I_N,
            K.I_M,
            K.I_VARIANT,
            K.I_BUFSIZE,
            K.I_SKIP_NONFINITE,
            *range(K.O_C, K.IST_SIZE),
        ]

    def _init_state(self) -> None:
        self._allocate(self._layout_for(self.config), K.IST_SIZE)
        n, m, cfg = self.n_sensors, self.n_motors, self.config
        if cfg.variant == "deprl":
            self._set_block("M", deprl_model(n, m, self._par[K.P_SIGN]), (m, n))
        else:
            self._set_block("C_update", cfg.init_feedback_strength * np.eye(m, n), (m, n))
            self._set_block("A", initial_model(n, m, cfg.init_model), (n, m))

    def _other_variant(self) -> tuple[str, tuple[str, ...]]:
        if self.config.variant == "lpzrobots":
            return "deprl", DEPRL_ONLY
        return "lpzrobots", LPZ_ONLY

    def changeable_settings(self) -> tuple[str, ...]:
        # the other variant's settings do nothing here, so they are not offered either
        other = self._other_variant()[1]
        return tuple(k for k in super().changeable_settings() if k not in other)

    def _why_fixed(self, name: str) -> str:
        other, names = self._other_variant()
        if name in names and name not in self.fixed_settings:
            return (
                f"{name} is a setting of variant {other!r}; variant {self.variant!r} does "
                "not use it"
            )
        return super()._why_fixed(name)

    def _after_set_param(self) -> None:
        self._ist[K.I_SKIP_NONFINITE] = int(self.config.skip_nonfinite)

    # ---- the interface beyond the base class -------------------------------------------
    @property
    def variant(self) -> str:
        return self.config.variant

    @property
    def C(self) -> np.ndarray:
        """(m, n) acting, normalised controller matrix, a read-only live view."""
        return self._view("C", (self.n_motors, self.n_sensors))

    @property
    def C_update(self) -> np.ndarray:
        """(m, n) the matrix before normalisation, a read-only live view."""
        return self._view("C_update", (self.n_motors, self.n_sensors))

    @property
    def h(self) -> np.ndarray:
        """(m,) controller bias, a read-only live view."""
        return self._view("h", (self.n_motors,))

    @property
    def learned_steps(self) -> int:
        """Learning steps applied."""
        return int(self._ist[K.I_LEARNED])

    def set_sent_motors(self, y_sent: np.ndarray) -> None:
        """Record the motors actually sent at the last step (e.g. with motor noise).

        They replace that step's entry of the motor history, which DEP reads in the bias
        update (and LpzRobots' model update); the held output of a skipped step stays
        the computed one.
        """
        y, t = self._sent_motors(y_sent)
        m = self.n_motors
        if self.config.variant == "deprl":
            off = self._layout["y_prev"][0]
        else:
            off = self._layout["Y"][0] + ((t - 1) % K.RING) * m
        self._buf[off : off + m] = y

    def inspect(self) -> dict[str, Any]:
        out = super().inspect()
        out["variant"] = self.config.variant
        out["skipped_steps"] = self.skipped_steps
        out["learned_steps"] = self.learned_steps
        out["rejected_updates"] = self.rejected_updates
        return out


# ---- porting an LpzRobots setup ----------------------------------------------------------
_PARAM_TO_SETTING = {
    "urate": "urate",
    "synboost": "synboost",
    "indnorm": "indnorm",
    "regularization": "regularization",
    "timedist": "timedist",
    "epsh": "eps_h",
    "epsA": "eps_a",
    "s4avg": "s4avg",
    "s4delay": "s4delay",
    "learningrule": "learning_rule",
}
_UNUSED_PARAMS = ("epsC", "damping", "evinterval")
_CONF_TO_SETTING = {"initFeedbackStrength": "init_feedback_strength", "initModel": "init_model"}
_UNUSED_CONF = (
    "learningRule",
    "learningRuleName",
    "useExtendedModel",
    "steps4Averaging",
    "steps4Delay",
    "calcEigenvalues",
    "factorS",
    "factorh",
    "buffersize",
)
_UNDESCRIBED_RULES = {2: "DHLRule", 3: "HLwFB", 4: "HLPlain"}


def _real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ConfigError(f"LpzRobots DEP {name} = {value!r} is not a number")
    if not math.isfinite(value):
        raise ConfigError(f"LpzRobots DEP {name} = {value!r} is not finite")
    return float(value)


def _integer(name: str, value: Any) -> int:
    v = _real(name, value)
    if v != int(v):
        raise ConfigError(f"LpzRobots DEP {name} = {value!r} must be an integer (an int in C++)")
    return int(v)


def _flag(name: str, value: Any) -> bool:
    if isinstance(value, bool | np.bool_) or value in (0, 1):
        return bool(value)
    raise ConfigError(f"LpzRobots DEP {name} = {value!r} must be true or false")


def lpzrobots_dep(
    n_sensors: int, n_motors: int, params: dict[str, Any], conf: dict[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Our settings for LpzRobots' DEP with these parameters and conf (variant lpzrobots).

    The parameter ``learningrule`` (default 0, DEPNormRule) wins over conf.learningRule,
    as in the C++, whose constructor registers it over the conf field; likewise the
    parameters s4avg, s4delay are what DEP reads, not conf.steps4Averaging/steps4Delay.
    epsC and damping are registered by the C++ but never used: accepted, they change
    nothing (as do useExtendedModel, calcEigenvalues, evinterval, factorS, factorh and
    learningRuleName). s4avg below 1 acts as 1 and s4delay is clipped to [1, 149], as in
    the C++.

    Raises:
        ConfigError: an unknown parameter or conf name, or a value we cannot honour
            (learningrule 2-4, buffersize != 150, a non-integer for a C++ int, ...),
            naming it.
    """
    check_dims(n_sensors, n_motors)
    for key in params:
        if key not in _PARAM_TO_SETTING and key not in _UNUSED_PARAMS:
            known = ", ".join([*_PARAM_TO_SETTING, *_UNUSED_PARAMS])
            raise ConfigError(f"unknown LpzRobots DEP parameter {key!r}; known: {known}")
    for key in conf:
        if key not in _CONF_TO_SETTING and key not in _UNUSED_CONF:
            known = ", ".join([*_CONF_TO_SETTING, *_UNUSED_CONF])
            raise ConfigError(f"unknown LpzRobots DEPConf field {key!r}; known: {known}")
    # the unused ones still have to be what LpzRobots would accept
    for key in _UNUSED_PARAMS:
        if key in params:
            _real(key, params[key])
    for key in ("useExtendedModel", "calcEigenvalues"):
        if key in conf:
            _flag(key, conf[key])
    for key in ("factorS", "factorh"):
        if key in conf:
            _real(key, conf[key])
    for key in ("steps4Averaging", "steps4Delay"):
        if key in conf:
            _integer(key, conf[key])
    if "learningRule" in conf:
        lr = _integer("learningRule", conf["learningRule"])
        if not 0 <= lr <= 4:
            raise ConfigError(f"LpzRobots DEPConf learningRule = {lr} is not a learning rule")
    if "learningRuleName" in conf and not isinstance(conf["learningRuleName"], str):
        raise ConfigError("LpzRobots DEPConf learningRuleName must be a string")
    if "buffersize" in conf and _integer("buffersize", conf["buffersize"]) != K.RING:
        raise ConfigError(
            f"LpzRobots DEP buffersize = {conf['buffersize']!r}: the C++ has a constant ring "
            f"of {K.RING}; no other value can be honoured"
        )

    s: dict[str, Any] = {"variant": "lpzrobots"}
    for key in ("urate", "synboost", "timedist", "epsh", "epsA"):
        if key in params:
            s[_PARAM_TO_SETTING[key]] = _real(key, params[key])
    if "regularization" in params:
        s["regularization"] = float(_integer("regularization", params["regularization"]))
    if "indnorm" in params:
        s["indnorm"] = _integer("indnorm", params["indnorm"])
    if "s4avg" in params:
        s["s4avg"] = max(_integer("s4avg", params["s4avg"]), 1)
    if "s4delay" in params:
        s["s4delay"] = min(max(_integer("s4delay", params["s4delay"]), 1), K.RING - 1)
    rule = _integer("learningrule", params.get("learningrule", 0))
    if rule in _UNDESCRIBED_RULES:
        raise ConfigError(
            f"LpzRobots DEP learningrule = {rule} ({_UNDESCRIBED_RULES[rule]}) is not "
            "implemented; 0 (DEPNormRule) and 1 (DEPRule) are"
        )
    if rule not in (0, 1):
        raise ConfigError(f"LpzRobots DEP learningrule = {rule} is not a learning rule")
    s["learning_rule"] = "norm" if rule == 0 else "plain"
    if "initFeedbackStrength" in conf:
        s["init_feedback_strength"] = _real("initFeedbackStrength", conf["initFeedbackStrength"])
    if "initModel" in conf:
        s["init_model"] = _flag("initModel", conf["initModel"])

    # validate here, so that an error names the LpzRobots name
    lpz_name = {v: k for k, v in {**_PARAM_TO_SETTING, **_CONF_TO_SETTING}.items()}
    try:
        DEPConfig(**s)
    except ConfigError as exc:
        msg = str(exc)
        ours = msg.split(" ", 1)[0]
        if ours in lpz_name:
            raise ConfigError(f"LpzRobots DEP {lpz_name[ours]}: {msg}") from None
        raise ConfigError(f"LpzRobots DEP: {msg}") from None
    return s, {}


LPZROBOTS = {"DEP": lpzrobots_dep}
"""LpzRobots class name -> adapter, for the registry."""


# ---- porting a DEP-RL setup ----------------------------------------------------------------
DEPRL_SETTINGS = (
    "kappa",
    "tau",
    "bias_rate",
    "time_dist",
    "s4avg",
    "buffer_size",
    "normalization",
    "regularization",
)
"""Keys of a DEP entry of DEP-RL's parameter files that are our settings, by the same name."""
_DEPRL_IGNORED = (
    "sensor_delay",  # in its files, read by nothing in its DEP class
    # read by its agents (when DEP acts), not by DEP
    "test_episode_every",
    "intervention_length",
    "intervention_proba",
)


def deprl_settings(params: Mapping[str, Any]) -> dict[str, Any]:
    """Our settings (variant deprl) for a DEP entry of DEP-RL's parameter files, such as
    the "DEP" or "DEP_ostrich" entry of its ``default_agents.json``.

    Its keys missing here keep DEP-RL's defaults (ours are the same). q_norm_selector
    must be "l2" (its "max" and "none" raise inside DEP-RL) and with_learning true (else
    its DEP never learns and returns 0: use ``step_no_learning``). sensor_delay and the
    agents' keys (test_episode_every, intervention_length, intervention_proba) are
    accepted and change nothing here.

    Raises:
        ConfigError: an unknown key or a value we cannot honour, naming it.
    """
    known = (*DEPRL_SETTINGS, "q_norm_selector", "with_learning", *_DEPRL_IGNORED)
    for key in params:
        if key not in known:
            raise ConfigError(f"unknown DEP-RL DEP parameter {key!r}; known: {', '.join(known)}")
    if params.get("q_norm_selector", "l2") != "l2":
        raise ConfigError(
            f"DEP-RL DEP q_norm_selector = {params['q_norm_selector']!r}: only 'l2' runs in "
            "DEP-RL ('max' and 'none' raise there)"
        )
    if params.get("with_learning", True) is not True:
        raise ConfigError(
            f"DEP-RL DEP with_learning = {params['with_learning']!r}: only true is ported "
            "(without learning its DEP returns 0); use step_no_learning to freeze a DEP"
        )
    settings: dict[str, Any] = {"variant": "deprl"}
    settings.update({k: params[k] for k in DEPRL_SETTINGS if k in params})
    try:
        DEPConfig(**settings)
    except ConfigError as exc:
        raise ConfigError(f"DEP-RL DEP: {exc}") from None
    return settings
