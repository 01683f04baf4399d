"""The paper's homeokinetic controller (Der, Hesse, Martius 2006, Section 2).

A thin stateful wrapper over the compiled step in :mod:`.kernel`, whose arithmetic is
the pure rule in :mod:`.rule`. Per step, with the sensor vector x_t:

1. learn from the delayed pair (x_{t-d}, y_{t-d}) and x_t (d = s4delay):
   xi = x_t - A y_{t-d} - b;  C, h descend E (eq. 9);  A, b follow the delta rule;
2. control: xbar_t = mean of the last s4avg sensor vectors, y_t = tanh(C xbar_t + h).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.config import from_mapping, param, to_mapping, validate
from homeokinesis.controllers import kernel as K
from homeokinesis.controllers.rule import DEFAULT_REGULARIZATION, energy_batched, terms
from homeokinesis.errors import ConfigError, HomeokinesisError, SensorError

INIT_MODES = ("small-random", "diagonal", "identity", "explicit")
ERROR_SCALINGS = ("none", "log", "root")
FORMAT_VERSION = 1


@dataclass(frozen=True)
class HomeokineticConfig:
    """Every setting of the homeokinetic controller, with its default."""

    eps_c: float = param(0.1, "learning rate of the controller C, h (eq. 9)", ge=0.0)
    eps_a: float = param(0.1, "learning rate of the world model A, b (delta rule)", ge=0.0)
    model_bias: bool = param(False, "learn a model bias b in x' = A y + b (off in the paper)")
    regularization: float = param(
        DEFAULT_REGULARIZATION,
        "lambda of the regularised pseudo-inverse (L L^T + lambda I)",
        gt=0.0,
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


class Homeokinetic:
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
        for name, val in (("n_sensors", n_sensors), ("n_motors", n_motors)):
            if isinstance(val, bool) or not isinstance(val, int | np.integer) or val <= 0:
                raise ConfigError(f"{name} must be a positive integer, got {val!r}")
        base = to_mapping(config) if config is not None else {}
        self.config: HomeokineticConfig = from_mapping(HomeokineticConfig, {**base, **overrides})
        self.n_sensors = n = int(n_sensors)
        self.n_motors = m = int(n_motors)
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        cfg = self.config
        self._layout = K.layout(n, m, cfg.s4avg, cfg.s4delay)
        self._buf = np.zeros(self._layout["_total"][0])
        self._ist = np.zeros(K.IST_SIZE, dtype=np.int64)
        self._ist[[K.I_N, K.I_M, K.I_AVG, K.I_DELAY]] = (n, m, cfg.s4avg, cfg.s4delay)
        self._ist[K.I_BIAS] = int(cfg.model_bias)
        self._ist[K.I_SKIP_NONFINITE] = int(cfg.skip_nonfinite)
        self._par = _params(cfg)
        self._xshape = (n,)
        self._yshape = (m,)
        self._init_parameters(C, h, A, b)

    # ---- state -----------------------------------------------------------------------
    def _block(self, name: str) -> np.ndarray:
        off, size = self._layout[name]
        return self._buf[off : off + size]

    def _view(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        v = self._block(name).reshape(shape)
        v.flags.writeable = False
        return v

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
            value = default if given is None else np.asarray(given, dtype=np.float64)
            if value.shape != shape:
                raise ConfigError(f"{name} must have shape {shape}, got {value.shape}")
            if not np.all(np.isfinite(value)):
                raise ConfigError(f"{name} has NaN or Inf entries")
            self._block(name)[:] = value.ravel()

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

    @property
    def t(self) -> int:
        """Number of steps taken (including skipped ones)."""
        return int(self._ist[K.I_T] + self._ist[K.I_SKIPPED])

    @property
    def skipped_steps(self) -> int:
        """Steps whose non-finite input was skipped (skip_nonfinite)."""
        return int(self._ist[K.I_SKIPPED])

    @property
    def rejected_updates(self) -> int:
        """Learning steps whose update was not finite and so not applied."""
        return int(self._ist[K.I_REJECTED])

    # ---- stepping --------------------------------------------------------------------
    def _check(self, x: Any) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=np.float64)
        if x.shape != self._xshape:
            raise SensorError(
                f"sensor vector must have shape {self._xshape}, got {x.shape}; nothing changed"
            )
        return x

    def _status(self, status: int, x: np.ndarray) -> None:
        if status == K.NONFINITE_INPUT:
            bad = np.flatnonzero(~np.isfinite(x)).tolist()
            raise SensorError(
                f"sensor vector has NaN or Inf at indices {bad}: {x.tolist()}; nothing changed "
                "(set skip_nonfinite=True to hold the motors and skip such steps)"
            )

    def step(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Learn from x_t, then return the motor values y_t.

        Args:
            x: (n_sensors,) sensor values at time t.
            out: optional (n_motors,) float64 array to write y_t into (no allocation).

        Returns:
            (n_motors,) motor values in (-1, 1): ``out``, or a new array.

        Raises:
            SensorError: wrong shape, or NaN/Inf (unless skip_nonfinite); no state changed.
        """
        # the common case inline: this is the hot path of every experiment
        if (
            out is not None
            and type(x) is np.ndarray
            and x.dtype == np.float64
            and x.shape == self._xshape
            and out.shape == self._yshape
            and out.dtype == np.float64
        ):
            status = K.step_one(self._buf, self._ist, self._par, x, out, True)
            if status:
                self._status(status, x)
            return out
        return self._step(x, out, True)

    def step_no_learning(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Like :meth:`step` but with C, h, A, b frozen; the histories still advance."""
        return self._step(x, out, False)

    def _step(self, x: Any, out: np.ndarray | None, learn: bool) -> np.ndarray:
        if type(x) is not np.ndarray or x.dtype != np.float64 or x.shape != self._xshape:
            x = self._check(x)
        if out is None:
            status, y = K.step(self._buf, self._ist, self._par, x, learn)
        else:
            if out.shape != (self.n_motors,) or out.dtype != np.float64:
                raise HomeokinesisError(f"out must be a float64 array of shape ({self.n_motors},)")
            y = out
            status = K.step_one(self._buf, self._ist, self._par, x, out, learn)
        if status:
            self._status(status, x)
        return y

    def set_sent_motors(self, y_sent: np.ndarray) -> None:
        """Record the motor values actually sent at the last step (e.g. with motor noise).

        The next update's model error xi = x_{t+1} - A y_sent - b then uses them.
        """
        y_sent = np.asarray(y_sent, dtype=np.float64)
        if y_sent.shape != (self.n_motors,) or not np.all(np.isfinite(y_sent)):
            raise SensorError(f"sent motor vector must be finite with shape ({self.n_motors},)")
        if self._ist[K.I_T] == 0:
            raise HomeokinesisError("set_sent_motors before the first step")
        d = self.config.s4delay
        slot = (self._ist[K.I_T] - 1) % d
        off = self._layout["ysent"][0] + slot * self.n_motors
        self._buf[off : off + self.n_motors] = y_sent

    def set_param(self, name: str, value: Any) -> None:
        """Change a learning setting at run time (e.g. ``eps_c``), validated.

        Settings that fix the state's shape (s4delay, s4avg, model_bias) and the
        initialisation ones cannot change after construction.
        """
        fixed = {
            "s4delay",
            "s4avg",
            "model_bias",
            "init",
            "init_c_scale",
            "init_a_gain",
            "init_a_gains",
            "init_max_draws",
        }
        if name in fixed:
            raise ConfigError(f"{name} cannot change after construction; make a new controller")
        self.config = from_mapping(HomeokineticConfig, {**to_mapping(self.config), name: value})
        self._par[:] = _params(self.config)
        self._ist[K.I_SKIP_NONFINITE] = int(self.config.skip_nonfinite)

    # ---- inspection and persistence --------------------------------------------------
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
        stats = self._block("stats")
        out: dict[str, Any] = {
            "E": float(stats[K.S_E]),
            "xi_norm": float(stats[K.S_XI]),
            "v_norm": float(stats[K.S_V]),
            "t": self.t,
            "skipped_steps": self.skipped_steps,
            "rejected_updates": self.rejected_updates,
            "C": self.C.copy(),
            "h": self.h.copy(),
            "A": self.A.copy(),
            "b": self.b.copy(),
        }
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
            regularization=self.config.regularization,
        )
        return t.L[0]

    def energy_now(self, x_next: np.ndarray) -> float:
        """E of the pending update if x_next were the next sensor vector (no state change)."""
        d = self.config.s4delay
        if self._ist[K.I_T] < d:
            raise HomeokinesisError("no history yet: take at least s4delay steps first")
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
                np.asarray(x_next, dtype=np.float64)[None],
                b,
                regularization=self.config.regularization,
            )[0]
        )

    def save(self, path: str | Path) -> None:
        """Store the complete state (parameters, histories, counters, random stream)."""
        meta = {
            "format": FORMAT_VERSION,
            "class": "Homeokinetic",
            "n_sensors": self.n_sensors,
            "n_motors": self.n_motors,
            "seed": self.seed,
            "config": to_mapping(self.config),
            "rng": self._rng.bit_generator.state,
        }
        with open(path, "wb") as f:
            np.savez(f, buf=self._buf, ist=self._ist, meta=np.array(json.dumps(meta)))

    @classmethod
    def _blank(
        cls, n_sensors: int, n_motors: int, config: HomeokineticConfig, seed: int | None
    ) -> Homeokinetic:
        """A controller with ``config`` whose state is about to be overwritten: no init
        draws are made (they would be discarded), whatever the init mode."""
        ctrl = cls(
            n_sensors,
            n_motors,
            config=dataclasses.replace(config, init="explicit"),
            seed=seed,
            C=np.zeros((n_motors, n_sensors)),
            A=np.zeros((n_sensors, n_motors)),
        )
        ctrl.config = config
        return ctrl

    @classmethod
    def _from_saved(cls, meta: dict[str, Any], buf: np.ndarray, ist: np.ndarray) -> Homeokinetic:
        config = from_mapping(HomeokineticConfig, meta["config"])
        ctrl = cls._blank(meta["n_sensors"], meta["n_motors"], config, meta["seed"])
        if buf.shape != ctrl._buf.shape or ist.shape != ctrl._ist.shape:
            raise HomeokinesisError("saved controller state does not match its configuration")
        ctrl._buf[:] = buf
        ctrl._ist[:] = ist
        ctrl._rng.bit_generator.state = meta["rng"]
        return ctrl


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
    return par


def load_controller(path: str | Path) -> Homeokinetic:
    """Load a controller stored by ``save``; it continues bit for bit."""
    with np.load(path, allow_pickle=False) as f:
        meta = json.loads(str(f["meta"]))
        buf = f["buf"].copy()
        ist = f["ist"].copy()
    if meta.get("format") != FORMAT_VERSION:
        raise HomeokinesisError(f"{path}: unknown controller file format {meta.get('format')!r}")
    kinds = {"Homeokinetic": Homeokinetic}
    if meta.get("class") not in kinds:
        raise HomeokinesisError(f"{path}: unknown controller class {meta.get('class')!r}")
    return kinds[meta["class"]]._from_saved(meta, buf, ist)
