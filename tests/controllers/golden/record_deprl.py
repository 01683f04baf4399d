"""Record DEP-RL's own DEP (``deprl/dep_controller.py`` of deprl 0.5.0) into deprl.jsonl.

Not part of the package or of CI: this runs in a virtual environment of its own, which
holds what DEP-RL's module needs (it wants numpy < 2)::

    python3.11 -m venv /tmp/deprl-venv
    /tmp/deprl-venv/bin/pip install "numpy<2" torch==2.13.0 "gymnasium<1.1"
    /tmp/deprl-venv/bin/pip install --no-deps --ignore-requires-python deprl==0.5.0
    /tmp/deprl-venv/bin/python tests/controllers/golden/record_deprl.py

``import deprl`` fails inside the package's vendored tonic, so the script loads the one
file ``dep_controller.py`` from the installed package by its path (nothing else of
deprl runs). Nothing of DEP-RL's code is in this repository; the script only drives it.

float64: the module sets torch's default dtype to float32 when it is imported and its
``step()`` casts every observation to float32. The recording sets the default dtype to
float64 after loading the module (every tensor the class creates, at ``_reset`` and in
its steps, then is float64) and replaces ``step()`` in a subclass by the same three
things done in float64: the observation as a float64 tensor, the controller reset when
the observation's shape changes (a batch of environments), a batch axis added to a
single observation. The float64 tensor is a copy of the observation, as the shipped
``torch.tensor`` makes one: the class's first smoothed observation is the observation
tensor itself, updated in place from then on, so a tensor sharing the caller's array
(``torch.as_tensor``, ``from_numpy``) would write into the recorded input. Everything
else runs as shipped. The shipped float32 code is then
run on the same inputs and its largest |y32 - y64| stored per case
(``float32_max_abs_dy``).

Most cases close the loop with a plant: x[t+1] = P y[t] + noise u[t], x[0] = noise u[0],
u ~ U[-1, 1) and P = -(0.9 I + 0.3 R / sqrt(m)) (R standard normal), drawn from
``numpy.random.default_rng(seed)``, R first; the sign makes activation shorten the
"muscle", as DEP-RL's M = -I assumes. A batch draws P and u per environment, in order.
The cases named slow_ and tiny_ are open loop (``OPEN_LOOP``): sines of random periods,
moving widely or barely. The recorded x is what a test replays; it never needs the plant.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SNAPSHOT_STEPS = (0, 1, 2, 5, 7, 8, 9, 10, 20, 45, 100, 299)
T = 300

# DEP-RL's published DEP settings over its default_agents.json "DEP" entry
MYOLEG = {"kappa": 1169.7, "tau": 40, "bias_rate": 0.002}
CASES = [
    # name, seed, m, batch, overrides of default_agents.json's "DEP"
    ("defaults_m1", 1, 1, 1, {}),
    ("defaults_m2", 2, 2, 1, {}),
    ("defaults_m5", 3, 5, 1, {}),
    ("defaults_m3_batch2", 4, 3, 2, {}),
    ("myoleg_m8", 5, 8, 1, MYOLEG),
    ("myoleg_m3", 6, 3, 1, MYOLEG),
    ("ostrich_m4", 7, 4, 1, "DEP_ostrich"),
    ("global_m4", 8, 4, 1, {"normalization": "global"}),
    ("global_m3_batch3", 9, 3, 3, {"normalization": "global"}),
    ("none_m3", 10, 3, 1, {"normalization": "none"}),
    # buffer_size = tau + time_dist: the shortest buffer the code reads without an IndexError
    ("tight_buffer_m3", 11, 3, 1, {"tau": 12, "time_dist": 3, "buffer_size": 15}),
    (
        "misc_m3",
        12,
        3,
        1,
        {
            "kappa": 5.0,
            "tau": 10,
            "time_dist": 0,
            "s4avg": 1,
            "bias_rate": -1.0,
            "regularization": 6,
            "buffer_size": 10,
        },
    ),
    ("bias_m2", 13, 2, 1, {"kappa": 3.0, "time_dist": 1, "bias_rate": 0.01, "s4avg": 3}),
    # open loop, slowly varying sensors (as muscle lengths are at a fine control step)
    ("slow_defaults_m4", 14, 4, 1, {}),
    ("slow_myoleg_m8", 15, 8, 1, MYOLEG),
    # open loop, sensors that barely move: where float32 loses most
    ("tiny_defaults_m4", 16, 4, 1, {}),
    ("tiny_myoleg_m8", 17, 8, 1, MYOLEG),
]
NOISE = 0.05
# open-loop inputs, by the case name's first word: x_i(t) = offset + amplitude
# sin(2 pi t / period_i + phase_i) + noise u, period_i ~ U[50, 200), phase_i ~ U[0, 2 pi)
OPEN_LOOP = {"slow": (0.0, 0.8, 1e-3), "tiny": (0.3, 1e-3, 1e-5)}


def load_dep_module():
    """DEP-RL's dep_controller.py, loaded from the installed package's folder by path."""
    spec = importlib.util.find_spec("deprl")  # finds the folder; imports nothing
    if spec is None or not spec.submodule_search_locations:
        sys.exit("deprl is not installed in this interpreter's environment (see the docstring)")
    path = Path(next(iter(spec.submodule_search_locations))) / "dep_controller.py"
    mod_spec = importlib.util.spec_from_file_location("deprl_dep_controller", path)
    module = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(module)
    return module, path


def make(module, torch, params, m, float64):
    """DEP-RL's DEP for m motors with these params, float64 (step() restated) or shipped."""
    import gymnasium as gym

    torch.set_default_dtype(torch.float64 if float64 else torch.float32)
    cls = module.DEP
    if float64:

        class DEP64(module.DEP):
            """DEP-RL's step() with the observation kept in float64 (see the docstring)."""

            def step(self, observations, steps=None):
                obs = torch.tensor(observations, dtype=torch.float64)  # a copy, as shipped
                if obs.shape != self.obs_spec:  # a batch of environments: reset for it
                    self.obs_spec = obs.shape
                    self._reset(obs.shape)
                if obs.ndim == 1:
                    obs = obs[None, :]
                return self._get_action(obs).numpy(force=True)

        cls = DEP64
    dep = cls()  # reads default_agents.json; replaced below, before initialize applies it
    dep.params = dict(params)
    dep.initialize(
        gym.spaces.Box(low=-np.inf, high=np.inf, shape=(m,)),
        gym.spaces.Box(low=-1, high=1, shape=(m,)),
    )
    return dep


def snapshot(dep, t):
    return {
        "t": t,
        "t_internal": int(dep.t),
        "buffer_len": len(dep.buffer),
        "C_update": dep.C.numpy().tolist(),  # the window sum (DEP-RL's C), (batch, m, m)
        "C": dep.C_norm.numpy().tolist(),  # acting, normalised (C_norm)
        "h": dep.Cb.numpy().tolist(),  # the bias (Cb), (batch, m)
    }


def record_case(module, torch, defaults, name, seed, m, batch, overrides):
    if isinstance(overrides, str):  # another entry of default_agents.json, whole
        params = dict(defaults[overrides])
        overrides = {k: params[k] for k in sorted(params)}
    else:
        params = {**defaults["DEP"], **overrides}
    rng = np.random.default_rng(seed)
    plants = [
        -(0.9 * np.eye(m) + 0.3 * rng.standard_normal((m, m)) / np.sqrt(m)) for _ in range(batch)
    ]
    kind = name.split("_")[0]
    slow = kind in OPEN_LOOP
    if slow:
        offset, amplitude, noise = OPEN_LOOP[kind]
        period = rng.uniform(50, 200, (batch, m))
        phase = rng.uniform(0, 2 * np.pi, (batch, m))
    xs = np.empty((T, batch, m))
    ys = np.empty((T, batch, m))
    snaps = []
    x = np.stack([NOISE * rng.uniform(-1, 1, m) for _ in range(batch)])
    dep = make(module, torch, params, m, float64=True)
    for t in range(T):
        if slow:
            u = rng.uniform(-1, 1, (batch, m))
            x = offset + amplitude * np.sin(2 * np.pi * t / period + phase) + noise * u
        xs[t] = x
        ys[t] = np.asarray(dep.step(x[0] if batch == 1 else x)).reshape(batch, m)
        if t in SNAPSHOT_STEPS:
            snaps.append(snapshot(dep, t))
        u = np.stack([rng.uniform(-1, 1, m) for _ in range(batch)])
        x = np.stack([plants[b] @ ys[t, b] for b in range(batch)]) + NOISE * u
    # the shipped float32 code on the same inputs
    dep32 = make(module, torch, params, m, float64=False)
    y32 = np.stack(
        [np.asarray(dep32.step(x[0] if batch == 1 else x)).reshape(batch, m) for x in xs]
    ).astype(np.float64)
    torch.set_default_dtype(torch.float64)
    dy = np.abs(y32 - ys).reshape(T, -1).max(axis=1)
    big = np.flatnonzero(dy > 1e-3)
    return {
        "case": name,
        "seed": seed,
        "n_sensors": m,
        "n_motors": m,
        "batch": batch,
        "T": T,
        "params": params,
        "params_set": overrides,
        "input": kind if slow else "closed_loop",
        "plant": None if slow else {"P": [p.tolist() for p in plants], "noise": NOISE},
        "x": xs.tolist(),
        "y": ys.tolist(),
        "snapshots": snaps,
        "float32_max_abs_dy": float(dy.max()),
        "float32_first_step_dy_over_1e-3": int(big[0]) if big.size else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=HERE / "deprl.jsonl")
    args = ap.parse_args()
    import torch

    module, path = load_dep_module()
    defaults = json.loads((path.parent / "param_files" / "default_agents.json").read_text())
    source = {
        "deprl": importlib.metadata.version("deprl"),
        "dep_controller_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "torch": torch.__version__,
        "numpy": np.__version__,
        "dtype": "float64 (step() restated in float64, see record_deprl.py)",
    }
    lines = []
    for name, seed, m, batch, overrides in CASES:
        case = record_case(module, torch, defaults, name, seed, m, batch, overrides)
        case["source"] = source
        lines.append(json.dumps(case, separators=(",", ":")))
        print(
            f"{name}: float32 max |dy| {case['float32_max_abs_dy']:.3g} "
            f"(first step over 1e-3: {case['float32_first_step_dy_over_1e-3']})"
        )
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
