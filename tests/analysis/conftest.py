"""Synthetic run directories in the documented on-disk format, with known answers.

The single-snake run (``snake_run``) has 12000 rows at log_every = 1 and 5 joints:

- sensors: |x| = 0.02 for steps < 1000, then 0.5 (motion onset by the window rule: 928);
- motors: motor 0 is 1.0 in magnitude every 4th step (saturation 0.25), motor 4 is 0.995
  every 10th step (0.1); all motors flip sign every step before 6000, afterwards only
  motors 0 and 1 do (2 of 5, not a majority), so 6000 of the 11999 pairs are flips;
- altitudes: sit-ups [2000, 2050), [3000, 3005) (too short), [4000, 4010), [5000, 5020)
  and [5021, 5040) (split by a row at exactly the threshold): 4 episodes; jumps [7000, 7003),
  [7100, 7101) (too short), [7200, 7202), and [7300, 7305) at exactly 0.5: 2 episodes;
- centre: walks the square (-3, 0), (-1, 0), (-1, 2), (-3, 2) once over steps 0..8000
  (2000 steps per side), then stays: path 8 m, hull area 4 m^2;
- params every 10 steps: diag(C) = 0.1 / 1.0 / 2.0 for steps < 930 / < 10800 / after,
  |offdiag C| = 0.01 / 0.2 / 0.3 with C_40 = -3 in the last phase; A = I with off-diagonal
  entries of +-0.1; b is NaN at step 500.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

N_STEPS = 12_000
N_JOINTS = 5
PARAM_EVERY = 10


def write_run(
    run_dir: Path,
    meta: dict,
    signals: dict[str, np.ndarray],
    params: dict[str, np.ndarray] | None,
    chunk_rows: int,
) -> Path:
    """Write meta.json and the streams as chunk files of ``chunk_rows`` rows each."""
    ts = run_dir / "timeseries"
    ts.mkdir(parents=True)
    (run_dir / "meta.json").write_text(json.dumps(meta))
    for stream, cols in (("signals", signals), ("params", params)):
        if cols is None:
            continue
        n = len(cols["step"])
        for start in range(0, n, chunk_rows):
            part = {k: v[start : start + chunk_rows] for k, v in cols.items()}
            table = pa.table({k: pa.array(v) for k, v in part.items()})
            pq.write_table(table, ts / f"{stream}-{int(part['step'][0]):010d}.parquet")
    return run_dir


def agent_meta(prefix: str, robot: str, n: int, observables: list[str]) -> dict:
    return {
        "prefix": prefix,
        "robot": robot,
        "n_sensors": n,
        "n_motors": n,
        "channel_names": [f"joint{i}" for i in range(n)],
        "observable_names": observables,
    }


def run_meta(agents: list[dict], steps: int, log_every: int = 1) -> dict:
    return {
        "agents": agents,
        "control_interval": 0.01,
        "log_every": log_every,
        "param_log_every": PARAM_EVERY,
        "steps": steps,
    }


def snake_signals(prefix: str, t: np.ndarray) -> dict[str, np.ndarray]:
    n = N_JOINTS
    out: dict[str, np.ndarray] = {}
    sign = np.where(t % 2 == 0, 1.0, -1.0)
    mag = np.where(t < 1000, 0.02, 0.5)
    for i in range(n):
        out[f"{prefix}/x{i}"] = mag * sign * (1 if i % 2 else -1)
    late = t >= 6000
    for i in range(n):
        s = sign if i < 2 else np.where(late, 1.0, sign)
        m = np.full(len(t), 0.5)
        if i == 0:
            m = np.where(t % 4 == 0, 1.0, 0.5)
        if i == 4:
            m = np.where(t % 10 == 0, 0.995, 0.5)
        out[f"{prefix}/y{i}"] = s * m
    E = t.astype(np.float64)
    E[0] = np.nan
    out[f"{prefix}/E"] = E
    out[f"{prefix}/xi_norm"] = np.full(len(t), 0.1)

    hi, lo = np.full(len(t), 0.1), np.full(len(t), 0.1)
    for a, b in ((2000, 2050), (3000, 3005), (4000, 4010), (5000, 5020), (5021, 5040)):
        hi[a:b] = 0.5
    hi[5020:5021], lo[5020:5021] = 0.3, 0.0  # posture exactly at the threshold: a split
    for a, b, h in ((7000, 7003, 0.6), (7100, 7101, 0.6), (7200, 7202, 0.6), (7300, 7305, 0.5)):
        lo[a:b], hi[a:b] = h, h + 0.1
    out[f"{prefix}/altitude_max"], out[f"{prefix}/altitude_min"] = hi, lo

    corners = np.array([[-3.0, 0.0], [-1.0, 0.0], [-1.0, 2.0], [-3.0, 2.0], [-3.0, 0.0]])
    u = np.clip(t / 2000.0, 0, 4)
    side = np.minimum(u.astype(int), 3)
    frac = (u - side)[:, None]
    xy = corners[side] * (1 - frac) + corners[side + 1] * frac
    out[f"{prefix}/center_x"], out[f"{prefix}/center_y"] = xy[:, 0], xy[:, 1]
    out[f"{prefix}/center_z"] = np.full(len(t), 0.1)
    return out


def snake_params(prefix: str, ps: np.ndarray) -> dict[str, np.ndarray]:
    n = N_JOINTS
    phase = np.where(ps < 930, 0, np.where(ps < 10800, 1, 2))
    diag = np.array([0.1, 1.0, 2.0])[phase]
    off = np.array([0.01, 0.2, 0.3])[phase]
    out: dict[str, np.ndarray] = {}
    for i in range(n):
        for j in range(n):
            v = diag if i == j else off * (1 if (i + j) % 2 else -1)
            if (i, j) == (4, 0):
                v = np.where(phase == 2, -3.0, v)
            out[f"{prefix}/C{i}_{j}"] = v
    for i in range(n):
        out[f"{prefix}/h{i}"] = np.zeros(len(ps))
    for i in range(n):
        for j in range(n):
            out[f"{prefix}/A{i}_{j}"] = np.full(len(ps), 1.0 if i == j else 0.1 * (-1) ** (i + j))
    for i in range(n):
        b = np.zeros(len(ps))
        b[ps == 500] = np.nan
        out[f"{prefix}/b{i}"] = b
    return out


OBSERVABLES = ["altitude_max", "altitude_min", "center_x", "center_y", "center_z"]


@pytest.fixture
def snake_run(tmp_path: Path) -> Path:
    t = np.arange(N_STEPS, dtype=np.int64)
    ps = np.arange(0, N_STEPS, PARAM_EVERY, dtype=np.int64)
    signals = {"step": t, "time": t * 0.01, **snake_signals("snake0", t)}
    params = {"step": ps, **snake_params("snake0", ps)}
    meta = run_meta([agent_meta("snake0", "snake", N_JOINTS, OBSERVABLES)], N_STEPS)
    return write_run(tmp_path / "run", meta, signals, params, chunk_rows=5000)


CONTACT_ON = [(100, 400), (1000, 1150), (2000, 2300), (2800, 3000)]
CONTACT_OFF = [(200, 205), (2100, 2110)]


@pytest.fixture
def multi_run(tmp_path: Path) -> Path:
    """Two snakes and an unknown robot 'blob0' (3 channels, no snake observables), 3000 steps.

    Contacts snake0-snake1: [100, 400) with a 5-step gap (one 300-step episode, freed),
    [1000, 1150) (too short), [2000, 2300) split by a 10-step gap into 100 + 190 (both
    too short), [2800, 3000) until the end (200 steps, not freed); 935 rows in contact.
    """
    n = 3000
    t = np.arange(n, dtype=np.int64)
    ps = np.arange(0, n, PARAM_EVERY, dtype=np.int64)
    contacts = np.zeros(n, dtype=np.int64)
    for a, b in CONTACT_ON:
        contacts[a:b] = 2
    for a, b in CONTACT_OFF:
        contacts[a:b] = 0
    signals = {"step": t, "time": t * 0.01}
    params = {"step": ps}
    for p in ("snake0", "snake1"):
        signals.update(snake_signals(p, t))
        params.update(snake_params(p, ps))
    signals["snake1/center_x"] = signals["snake1/center_x"] + 5.0
    rng = np.random.default_rng(0)
    for i in range(3):
        signals[f"blob0/x{i}"] = rng.normal(size=n)
        signals[f"blob0/y{i}"] = np.tanh(rng.normal(size=n))
        for j in range(3):
            params[f"blob0/C{i}_{j}"] = np.full(len(ps), float(i == j))
            params[f"blob0/A{i}_{j}"] = np.full(len(ps), float(i == j))
    signals["blob0/E"] = np.full(n, 2.0)
    signals["blob0/foo"] = np.zeros(n)
    signals["contacts/snake0-snake1"] = contacts
    meta = run_meta(
        [
            agent_meta("snake0", "snake", N_JOINTS, OBSERVABLES),
            agent_meta("snake1", "snake", N_JOINTS, OBSERVABLES),
            agent_meta("blob0", "mystery", 3, ["foo"]),
        ],
        n,
    )
    return write_run(tmp_path / "multi", meta, signals, params, chunk_rows=1200)


# --- a model-file body with a MuJoCo reset ---------------------------------------------------

MODEL_STEPS = 8000
MODEL_RESET_STEP = 3000


def model_signals(t: np.ndarray, *, reset_at: int | None) -> dict[str, np.ndarray]:
    """Two actuated joints (qpos7, qpos8) still before step 1000, then a triangle wave of
    slope 0.02 rad per step (joint speed / model.speed 0.02 / (0.01 * 10) = 0.2 in every
    row); the root walks 1 mm per step along x, upside down in [4000, 5000). At
    ``reset_at`` MuJoCo resets: the count steps up, the root and the joints are back at
    the start, motor 0 jumps across zero there."""
    n = len(t)
    local = t if reset_at is None else np.where(t >= reset_at, t - reset_at, t)
    phase = np.clip(local - 1000, 0, None)
    tri = 0.02 * np.where((phase // 100) % 2 == 0, phase % 100, 100 - phase % 100)
    out: dict[str, np.ndarray] = {
        "qpos7": tri,
        "qpos8": -tri,
        "body0/root_x": 0.001 * local,
        "body0/root_y": np.zeros(n),
        "body0/root_z": np.where((t >= 4000) & (t < 5000), 0.05, 0.3),
        "body0/root_up": np.where((t >= 4000) & (t < 5000), -1.0, 1.0),
    }
    y0 = np.full(n, 0.4)
    y0[6000:6100:2] = -0.7  # 100 pairs at which motor 0 jumps 1.1 across zero
    if reset_at is not None:
        y0[reset_at] = -0.9  # the reset row: its pairs would be chatter, they are left out
        out["mujoco_resets"] = (t >= reset_at).astype(np.int64)
    out["body0/y0"], out["body0/y1"] = y0, np.full(n, 0.2)
    out["body0/x0"], out["body0/x1"] = np.zeros(n), np.zeros(n)
    return out


def model_agent(*, root_moves: bool = True, lying: float | None = None) -> dict:
    joints = [
        {"name": "hip", "type": "hinge", "range": [-1.0, 1.0], "qpos_column": "qpos7"},
        {"name": "knee", "type": "hinge", "range": [-1.0, 1.0], "qpos_column": "qpos8"},
    ]
    ch = {"sensors_choice": "joint_velocity", "speed": 10.0, "root_body": "torso"}
    ch |= {"free_root": root_moves, "root_moves": root_moves, "joints": joints}
    if lying is not None:
        ch["root_lying_height"] = lying
        ch["root_start_height"] = 0.3  # its logged height before the dip
    return {
        **agent_meta("body0", "model", 2, ["root_x", "root_y", "root_z", "root_up"]),
        "channel_names": ["hip", "knee"],
        "characterization": ch,
    }


def write_model_run(
    run_dir: Path,
    *,
    reset_at: int | None = MODEL_RESET_STEP,
    root_moves: bool = True,
    lying: float | None = None,
) -> Path:
    t = np.arange(MODEL_STEPS, dtype=np.int64)
    signals = {"step": t, "time": t * 0.01, **model_signals(t, reset_at=reset_at)}
    meta = run_meta([model_agent(root_moves=root_moves, lying=lying)], MODEL_STEPS)
    return write_run(run_dir, meta, signals, None, chunk_rows=3000)


@pytest.fixture
def model_run(tmp_path: Path) -> Path:
    return write_model_run(tmp_path / "model", lying=0.1)
