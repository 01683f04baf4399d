"""The paper's homeokinetic controller (Der, Hesse, Martius 2006, Section 2).

A thin stateful wrapper over the compiled step in :mod:`.kernel`, whose arithmetic is
the pure rule in :mod:`.rule`. Per step, with the sensor vector x_t:

1. learn from the delayed pair (x_{t-d}, y_{t-d}) and x_t (d = s4delay):
   xi = x_t - A y_{t-d} - b;  C, h descend E (eq. 9);  A, b follow the delta rule;
2. control: xbar_t = mean of the last s4avg sensor vectors, y_t = tanh(C xbar_t + h).

``order="act-learn"`` swaps the two (y_t from the parameters before this step's update,
as LpzRobots' controllers do); ``learn_after`` holds learning back for the first steps.
``solve`` picks how v solves L v = xi (see :mod:`.rule`): the exact pseudo-inverse by
default, or the former fixed-lambda Tikhonov solve.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from homeokinesis.config import param, validate
from homeokinesis.controllers import kernel as K
from homeokinesis.controllers.base import KernelController, as_real_array
from homeokinesis.controllers.rule import (
    DEFAULT_REGULARIZATION,
    DEFAULT_SINGULAR_RCOND,
    SOLVES,
    energy_batched,
    terms,
)
from homeokinesis.errors import ConfigError, HomeokinesisError

INIT_MODES = ("small-random", "diagonal", "identity", "explicit")
ERROR_SCALINGS = ("none", "log", "root")
ORDERS = ("learn-act", "act-learn")


@dataclass(frozen=True)
class HomeokineticConfig:
    """Every setting of the homeokinetic controller, with its default."""

    rule: str = param("homeokinetic", "the learning rule", choices=("homeokinetic",))
    eps_c: float = param(0.1, "learning rate of the controller C, h (eq. 9)", ge=0.0)
    eps_a: float = param(0.1, "learning rate of the world model A, b (delta rule)", ge=0.0)
    model_bias: bool = param(False, "learn a model bias b in x' = A y + b (off in the paper)")
    solve: str = param(
        "exact",
        "how v solves L v = xi: exact (the pseudo-inverse L^+ xi, regularised only where L "
        "is singular) or tikhonov (L^T (L L^T + regularization I)^-1 xi, the former default)",
        choices=SOLVES,
    )
    regularization: float = param(
        DEFAULT_REGULARIZATION,
        "lambda of the regularised solve (L L^T + lambda I): solve=tikhonov, lambda itself; "
        "solve=exact, only where L is singular, lambda = regularization |L|_F^2",
        gt=0.0,
    )
    singular_rcond: float = param(
        DEFAULT_SINGULAR_RCOND,
        "solve=exact: L is singular (v then regularised) when its smallest pivot is <= "
        "singular_rcond times its largest",
        gt=0.0,
        lt=1.0,
    )
    clip_c: float = param(0.1, "each element of a C update is clipped to +-clip_c", gt=0.0)
    clip_h: float = param(0.1, "each element of an h update is clipped to +-clip_h", gt=0.0)
    clip_a: float = param(0.1, "each element of an A or b update is clipped to +-clip_a", gt=0.0)
    error_scaling: str = param(
        "none",
        "scale the C, h gradient: none, log (of ln(E+e0)), root (of sqrt(E+e0))",
        choices=ERROR_SCALINGS,
    )
    error_offset: float = param(1e-3, "e0 of the log and root error scalings", gt=0.0)
    damping: float = param(0.0, "decay of C per step: dC -= damping * C", ge=0.0)
    s4delay: int = param(1, "the update pairs x_t with x, y of d steps before", ge=1)
    s4avg: int = param(1, "the controller sees the mean of the last s4avg sensor vectors", ge=1)
    order: str = param(
        "learn-act",
        "per step: learn-act (learn from x_t, then act with the new parameters) or "
        "act-learn (act with the old parameters, then learn; LpzRobots' order)",
        choices=ORDERS,
    )
    learn_after: int = param(
        0, "learning starts at step index learn_after (0: as soon as s4delay allows)", ge=0
    )
    init: str = param(
        "small-random",
        "initial C, A: small-random (Sec. 3), diagonal (Sec. 4), identity, explicit",
        choices=INIT_MODES,
    )
    init_c_scale: float = param(0.05, "size of the initial random entries of C", ge=0.0)
    init_a_gain: float = param(1.0, "diagonal of the initial world model A", gt=0.0)
    init_a_gains: tuple[float, ...] = param(
        (), "per-channel diagonal of the initial A (min(n, m) values); empty: init_a_gain"
    )
    init_max_draws: int = param(100, "small-random: draws of C until det > 0", ge=1)
    skip_nonfinite: bool = param(
        False, "on NaN/Inf input hold the motors and count a skipped step instead of raising"
    )

    def __post_init__(self) -> None:
        validate(self)
        if not all(np.isfinite(g) and g != 0 for g in self.init_a_gains):
            raise ConfigError(f"init_a_gains must be finite and non-zero: {self.init_a_gains}")


def _det_sign_check(C: np.ndarray, A: np.ndarray) -> float:
    """det of the loop map at z = 0: of A C (n x n) if n <= m, else of C A (m x m).

    Both have the same nonzero eigenvalues; the smaller one is the one whose
    determinant is not trivially zero.
    """
    n, m = A.shape
    return float(np.linalg.det(A @ C if n <= m else C @ A))


class Homeokinetic(KernelController):
    """The homeokinetic controller y = tanh(C x + h) with world model x' = A y + b.

    Args:
        n_sensors: n, length of the sensor vector.
        n_motors: m, length of the motor vector.
        config: all settings; keyword overrides (``eps_c=...``) are applied on top.
        seed: seed of the generator used for the random initialisation.
        C, h, A, b: explicit initial matrices (m x n), (m,), (n x m), (n,); each one
            given replaces what the init mode drew; init="explicit" needs C and A.
        **overrides: any :class:`HomeokineticConfig` field.

    Raises:
        ConfigError: an unknown or invalid setting, or bad dimensions.
    """

    rule = "homeokinetic"
    config_class = HomeokineticConfig
    step_one = K.step_one
    wired_step = K.wired_step
    batch_step = K.batch_step
    batch_step_threads = K.batch_step_threads
    param_blocks: ClassVar[dict[str, Any]] = {
        "C": lambda n, m: (m, n),
        "h": lambda n, m: (m,),
        "A": lambda n, m: (n, m),
        "b": lambda n, m: (n,),
    }
    stats_fields = ("E", "xi_norm", "v_norm")
    fixed_settings = frozenset(
        {
            "s4delay",
            "s4avg",
            "order",
            "model_bias",
            "init",
            "init_c_scale",
            "init_a_gain",
            "init_a_gains",
            "init_max_draws",
        }
    )
    # carried from step to step; the rest of buf is scratch and stats
    state_blocks = ("C", "h", "A", "b", "xraw", "xin", "ysent", "y")
    ist_t = K.I_T
    ist_skipped = K.I_SKIPPED
    ist_rejected = K.I_REJECTED
    ist_learned = K.I_LEARNED

    def __init__(
        self,
        n_sensors: int,
        n_motors: int,
        *,
        config: HomeokineticConfig | None = None,
        seed: int | None = 0,
        C: np.ndarray | None = None,
        h: np.ndarray | None = None,
        A: np.ndarray | None = None,
        b: np.ndarray | None = None,
        **overrides: Any,
    ) -> None:
        self._given = (C, h, A, b)
        super().__init__(n_sensors, n_motors, config=config, seed=seed, **overrides)
        del self._given

    # ---- state -----------------------------------------------------------------------
    def _layout_for(self, cfg: HomeokineticConfig) -> dict[str, tuple[int, int]]:
        return K.layout(self.n_sensors, self.n_motors, cfg.s4avg, cfg.s4delay)

    def _ist_size(self) -> int:
        return K.IST_SIZE

    def _par_from_config(self, cfg: HomeokineticConfig) -> np.ndarray:
        return _params(cfg)

    def _allocate(self, layout: dict[str, tuple[int, int]], ist_size: int) -> None:
        super()._allocate(layout, ist_size)
        cfg = self.config
        self._ist[[K.I_N, K.I_M, K.I_AVG, K.I_DELAY]] = (
            self.n_sensors,
            self.n_motors,
            cfg.s4avg,
            cfg.s4delay,
        )
        self._ist[K.I_BIAS] = int(cfg.model_bias)
        self._ist[K.I_SKIP_NONFINITE] = int(cfg.skip_nonfinite)

    def _init_state(self) -> None:
        self._allocate(self._layout_for(self.config), K.IST_SIZE)
        self._init_parameters(*self._given)

    def _fixed_ist_slots(self) -> list[int]:
        return [K.I_N, K.I_M, K.I_AVG, K.I_DELAY, K.I_BIAS, K.I_SKIP_NONFINITE]

    def _after_set_param(self) -> None:
        self._ist[K.I_SKIP_NONFINITE] = int(self.config.skip_nonfinite)

    def _init_parameters(self, C, h, A, b) -> None:
        n, m, cfg, rng = self.n_sensors, self.n_motors, self.config, self._rng
        if cfg.init == "explicit" and (C is None or A is None):
            raise ConfigError("init='explicit' needs the matrices C (m x n) and A (n x m)")
        if cfg.init_a_gains:
            if len(cfg.init_a_gains) != min(n, m):
                raise ConfigError(
                    f"init_a_gains has {len(cfg.init_a_gains)} values; it needs min(n, m) = "
                    f"{min(n, m)}, one per channel"
                )
            A0 = _pad(np.diag(np.asarray(cfg.init_a_gains, dtype=np.float64)), n, m)
        else:
            A0 = np.eye(n, m) * cfg.init_a_gain
        if cfg.init == "identity":
            C0 = np.eye(m, n)
        elif cfg.init == "diagonal":
            # Section 4: decoupled loops, very small positive self-couplings
            C0 = np.diag(cfg.init_c_scale * rng.uniform(0.5, 1.5, size=min(m, n)))
            C0 = _pad(C0, m, n)
        elif cfg.init == "small-random":
            # Section 3: small random C, re-drawn until det > 0 (no flip bifurcation)
            A_check = A if A is not None else A0
            for _ in range(cfg.init_max_draws):
                C0 = rng.uniform(-cfg.init_c_scale, cfg.init_c_scale, size=(m, n))
                if _det_sign_check(C0, A_check) > 0:
                    break
            else:
                raise HomeokinesisError(
                    f"no small-random C with det > 0 in {cfg.init_max_draws} draws; "
                    "raise init_max_draws or give C explicitly"
                )
        else:
            C0 = np.zeros((m, n))
        for name, given, default, shape in (
            ("C", C, C0, (m, n)),
            ("h", h, np.zeros(m), (m,)),
            ("A", A, A0, (n, m)),
            ("b", b, np.zeros(n), (n,)),
        ):
            self._set_block(name, default if given is None else given, shape)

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
        """(n, m) world model matrix, a read-only live view."""
        return self._view("A", (self.n_sensors, self.n_motors))

    @property
    def b(self) -> np.ndarray:
        """(n,) world model bias (zero unless model_bias), a read-only live view."""
        return self._view("b", (self.n_sensors,))

    def set_sent_motors(self, y_sent: np.ndarray) -> None:
        """Record the motor values actually sent at the last step (e.g. with motor noise).

        The next update's model error xi = x_{t+1} - A y_sent - b then uses them.
        """
        y_sent, t = self._sent_motors(y_sent)
        slot = (t - 1) % self.config.s4delay
        off = self._layout["ysent"][0] + slot * self.n_motors
        self._buf[off : off + self.n_motors] = y_sent

    # ---- inspection ------------------------------------------------------------------
    def _history(self, name: str, width: int, back: int) -> np.ndarray:
        d = self.config.s4delay
        slot = (self._ist[K.I_T] - back) % d
        off = self._layout[name][0] + slot * width
        return self._buf[off : off + width].copy()

    def inspect(self) -> dict[str, Any]:
        """Named internal quantities for logging.

        E, xi_norm, v_norm are those of the last learning step. The L quantities
        (det sign, log|det|, smallest singular value, spectral radius) are evaluated
        at the current parameters and the last controller input.
        """
        out = super().inspect()
        out["skipped_steps"] = self.skipped_steps
        out["rejected_updates"] = self.rejected_updates
        L = self.loop_jacobian()
        sign, logabs = np.linalg.slogdet(L)
        out["det_L_sign"] = float(sign)
        out["det_L_logabs"] = float(logabs)
        out["L_sigma_min"] = float(np.linalg.svd(L, compute_uv=False)[-1])
        out["L_spectral_radius"] = float(np.max(np.abs(np.linalg.eigvals(L))))
        return out

    def loop_jacobian(self) -> np.ndarray:
        """L = A diag(g'(C xbar + h)) C at the last controller input xbar (eq. 12): (n, n)."""
        xin = (
            self._history("xin", self.n_sensors, 1)
            if self._ist[K.I_T]
            else np.zeros(self.n_sensors)
        )
        t = terms(
            self.C[None],
            self.h[None],
            self.A[None],
            xin[None],
            np.zeros((1, self.n_motors)),
            np.zeros((1, self.n_sensors)),
            solve="tikhonov",  # only L is used: the solve does not matter
        )
        return t.L[0]

    def energy_now(self, x_next: np.ndarray) -> float:
        """E of the pending update if x_next were the next sensor vector (no state change)."""
        d = self.config.s4delay
        if self._ist[K.I_T] < d:
            raise HomeokinesisError("no history yet: take at least s4delay steps first")
        x_next = as_real_array(x_next, (self.n_sensors,), "x_next")
        xd = self._history("xin", self.n_sensors, d)
        yd = self._history("ysent", self.n_motors, d)
        b = self.b[None] if self.config.model_bias else None
        return float(
            energy_batched(
                self.C[None],
                self.h[None],
                self.A[None],
                xd[None],
                yd[None],
                x_next[None],
                b,
                solve=self.config.solve,
                regularization=self.config.regularization,
                singular_rcond=self.config.singular_rcond,
            )[0]
        )


def _pad(M: np.ndarray, rows: int, cols: int) -> np.ndarray:
    out = np.zeros((rows, cols))
    out[: M.shape[0], : M.shape[1]] = M
    return out


def _params(cfg: HomeokineticConfig) -> np.ndarray:
    par = np.zeros(K.PAR_SIZE)
    par[K.P_EPS_C] = cfg.eps_c
    par[K.P_EPS_A] = cfg.eps_a
    par[K.P_REG] = cfg.regularization
    par[K.P_CLIP_C] = cfg.clip_c
    par[K.P_CLIP_H] = cfg.clip_h
    par[K.P_CLIP_A] = cfg.clip_a
    par[K.P_SCALING] = K.SCALING_CODES[cfg.error_scaling]
    par[K.P_OFFSET] = cfg.error_offset
    par[K.P_DAMPING] = cfg.damping
    par[K.P_SOLVE] = K.SOLVE_CODES[cfg.solve]
    par[K.P_RCOND] = cfg.singular_rcond
    par[K.P_ORDER] = K.ORDER_CODES[cfg.order]
    par[K.P_LEARN_AFTER] = cfg.learn_after
    return par
