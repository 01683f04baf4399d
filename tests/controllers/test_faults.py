"""Faults reproduced and refused (issue 12): edited, damaged and foreign controller files,
set_param values the settings do not allow, complex sensor input.

The kernels index their state without bounds checks, so whatever reaches them must have
been checked: a loaded file against its own metadata, a new setting by its settings
class, an input by the step. Each test below is a reproducer of one way in.
"""

from __future__ import annotations

import io
import json
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from homeokinesis import ConfigError, HomeokinesisError, SensorError
from homeokinesis.controllers import load_controller, make_controller
from homeokinesis.controllers.base import KernelController
from homeokinesis.controllers.batched import Batched
from homeokinesis.controllers.homeokinetic import Homeokinetic

N, M = 3, 2  # n != m, so that a transposed dimension shows
SETUPS: dict[str, tuple[str, dict[str, Any]]] = {
    "homeokinetic": ("homeokinetic", {"s4avg": 2, "s4delay": 2}),
    "homeokinetic-act-learn": ("homeokinetic", {"order": "act-learn", "model_bias": True}),
    "sox": ("sox", {"s4avg": 2, "creativity": 0.1}),
    "dep": ("dep", {"eps_a": 0.05}),
    "deprl": ("dep", {"variant": "deprl", "buffer_size": 30, "time_dist": 2}),
}
NAMES = sorted(SETUPS)


def build(name: str, steps: int = 40, seed: int = 0) -> KernelController:
    """A controller of setup ``name`` driven ``steps`` steps around a linear plant."""
    rule, kw = SETUPS[name]
    ctrl = make_controller(rule, N, M, seed=seed, **kw)
    rng = np.random.default_rng(seed)
    x = np.zeros(N)
    for _ in range(steps):
        y = ctrl.step(x)
        x = 0.8 * np.resize(y, N) + 0.05 * rng.uniform(-1, 1, N)
    return ctrl


def contents(path: Path) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    with np.load(path) as f:
        return json.loads(str(f["meta"])), f["buf"].copy(), f["ist"].copy()


def write(path: Path, meta: dict[str, Any], buf: np.ndarray, ist: np.ndarray) -> Path:
    with open(path, "wb") as fh:
        np.savez(fh, buf=buf, ist=ist, meta=np.array(json.dumps(meta)))
    return path


def snapshot(ctrl: KernelController) -> tuple[Any, ...]:
    return ctrl.config, ctrl._buf.copy(), ctrl._ist.copy(), ctrl._par.copy()


def assert_unchanged(ctrl: KernelController, before: tuple[Any, ...]) -> None:
    config, buf, ist, par = before
    assert ctrl.config == config
    assert np.array_equal(ctrl._buf, buf, equal_nan=True)
    assert np.array_equal(ctrl._ist, ist) and np.array_equal(ctrl._par, par)


def assert_clean(exc: BaseException, path: Path | None = None) -> None:
    """A one-line error of ours, naming the file, with no internals chained to it."""
    assert isinstance(exc, HomeokinesisError), repr(exc)
    text = str(exc)
    assert "\n" not in text and text
    if path is not None:
        assert str(path) in text
    assert exc.__cause__ is None and (exc.__context__ is None or exc.__suppress_context__)


def refused(path: Path, match: str | None = None) -> HomeokinesisError:
    with pytest.raises(HomeokinesisError, match=match) as info:
        load_controller(path)
    assert_clean(info.value, path)
    return info.value


# ---- edited integers: never a crash -----------------------------------------------------
CHILD = r"""
import json, sys
import numpy as np
from homeokinesis.controllers import load_controller
for path in sys.argv[1:]:
    try:
        ctrl = load_controller(path)
    except Exception as exc:  # reported, judged by the parent
        print(json.dumps({"path": path, "error": type(exc).__name__, "message": str(exc)}))
        continue
    x, ok = np.linspace(-0.5, 0.5, ctrl.n_sensors), True
    for t in range(30):
        y = ctrl.step(x + 0.01 * t)
        ok = ok and bool(np.all(np.isfinite(y)) and np.all(np.abs(y) <= 1.0))
    print(json.dumps({"path": path, "error": None, "motors_ok": ok}), flush=True)
"""


def _integer_edits(name: str, folder: Path) -> dict[str, bool]:
    """Files with integers of a saved controller edited -> whether it must be refused."""
    ctrl = build(name)
    ctrl.save(folder / f"{name}.npz")
    meta, buf, ist = contents(folder / f"{name}.npz")
    fixed = set(ctrl._fixed_ist_slots())
    out: dict[str, bool] = {}

    def edit(tag: str, must_refuse: bool, meta=meta, ist=ist) -> None:
        out[str(write(folder / f"{name}-{tag}.npz", meta, buf, ist))] = must_refuse

    for i in range(ist.size):
        for k, value in enumerate((int(ist[i]) + 1, -1, 2**63 - 1)):
            edited = ist.copy()
            edited[i] = value
            # a slot written from the dimensions and settings, or a count out of range
            edit(f"ist{i}-{k}", i in fixed or k > 0, ist=edited)
    # two integers at once: the dimensions in ist, transposed and grown
    for tag, (n, m) in {"transposed": (M, N), "grown": (N + 5, M + 5)}.items():
        edited = ist.copy()
        edited[[0, 1]] = n, m  # ist[0], ist[1] are n and m in every rule
        edit(f"ist-{tag}", True, ist=edited)
        edit(f"meta-{tag}", True, meta={**meta, "n_sensors": n, "n_motors": m})
        edit(f"both-{tag}", True, meta={**meta, "n_sensors": n, "n_motors": m}, ist=edited)
    return out


def test_edited_integers_are_refused_and_never_crash(tmp_path):
    """Reproducer: a saved controller of each rule with its integers edited (dimensions,
    block offsets, ring sizes, flags, counters), loaded and stepped in a subprocess: a
    bad index would be a segfault (rc 139) there, not here. Every edit of a slot the
    kernel indexes with is refused, with one line naming the file."""
    expected: dict[str, bool] = {}
    for name in NAMES:
        expected.update(_integer_edits(name, tmp_path))
    run = subprocess.run(
        [sys.executable, "-c", CHILD, *expected],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, (run.returncode, run.stderr[-2000:])
    results = [json.loads(line) for line in run.stdout.splitlines()]
    assert len(results) == len(expected)
    for r in results:
        if r["error"] is None:
            assert not expected[r["path"]], f"{r['path']} loaded"
            assert r["motors_ok"], r["path"]
        else:
            assert r["error"] in ("HomeokinesisError", "ConfigError"), r
            assert "\n" not in r["message"] and r["path"] in r["message"], r


@pytest.mark.parametrize("name", NAMES)
def test_every_ist_slot_is_checked_on_load(name):
    """Each slot of ist is a dimension/offset/flag (must match), a counter or has a
    range: a new slot in a kernel without a check fails here."""
    ctrl = build(name, steps=0)
    covered = set(ctrl._fixed_ist_slots()) | set(ctrl._counter_slots().values())
    covered |= {i for i, _, _ in ctrl._ist_ranges()}
    assert covered == set(range(ctrl._ist.size))


@pytest.mark.parametrize("name", NAMES)
def test_counts_out_of_range_are_refused(tmp_path, name):
    ctrl = build(name)
    ctrl.save(tmp_path / "c.npz")
    meta, buf, ist = contents(tmp_path / "c.npz")
    edited = ist.copy()
    edited[ctrl.ist_t] = -5
    refused(write(tmp_path / "t.npz", meta, buf, edited), "count of steps is -5")
    edited = ist.copy()
    edited[ctrl.ist_learned] = edited[ctrl.ist_t] + 1
    refused(write(tmp_path / "l.npz", meta, buf, edited), "learning updates in")


def test_sox_lu_row_order_out_of_range_is_refused(tmp_path):
    from homeokinesis.controllers.sox import kernel as SK

    ctrl = build("sox")
    ctrl.save(tmp_path / "c.npz")
    meta, buf, ist = contents(tmp_path / "c.npz")
    ist[SK.I_PIV] = max(N, M)
    refused(write(tmp_path / "p.npz", meta, buf, ist), rf"ist\[{SK.I_PIV}\] is 3, not in \[0, 2\]")


# ---- NaN parameters and histories -------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_nan_state_is_refused(tmp_path, name):
    """Reproducer: a file with a NaN parameter loaded and gave NaN motors forever (the
    learning step rejects non-finite updates, so nothing ever repaired it)."""
    ctrl = build(name)
    ctrl.save(tmp_path / "c.npz")
    meta, buf, ist = contents(tmp_path / "c.npz")
    blocks = [b for b in ctrl.state_blocks if b in ctrl._layout]
    assert "C" in blocks and "h" in blocks
    for block in blocks:
        for bad in (np.nan, np.inf, -np.inf):
            edited = buf.copy()
            off, size = ctrl._layout[block]
            edited[off + size - 1] = bad
            path = write(tmp_path / f"{block}.npz", meta, edited, ist)
            refused(path, f"its {block} has NaN or Inf")
    off, _ = ctrl._layout["y"]
    edited = buf.copy()
    edited[off] = 1.5  # held on a skipped input: the motors would leave [-1, 1]
    refused(write(tmp_path / "y.npz", meta, edited, ist), "outside")


def test_scratch_and_stats_may_hold_nan(tmp_path):
    """Only the carried state is checked: a step that was rejected leaves NaN in the
    stats, and such a controller saves and loads."""
    ctrl = make_controller("sox", 2, 2, sense=1e308)  # eps = 2 sense mu (C v) overflows
    for _ in range(12):
        ctrl.step(np.full(2, 0.1))
    assert ctrl.rejected_updates > 0 and not np.all(np.isfinite(ctrl.stats_view()))
    ctrl.save(tmp_path / "c.npz")
    back = load_controller(tmp_path / "c.npz")
    x = np.full(2, 0.2)
    assert np.array_equal(ctrl.step(x), back.step(x))


@pytest.mark.parametrize(
    ("rule", "key", "value"),
    [
        ("homeokinetic", "eps_c", float("inf")),
        ("homeokinetic", "eps_a", float("nan")),
        ("homeokinetic", "learn_after", 10**400),
        ("sox", "eps_c", float("-inf")),
        ("dep", "urate", float("inf")),
    ],
)
def test_non_finite_saved_settings_are_refused(tmp_path, rule, key, value):
    make_controller(rule, N, M).save(tmp_path / "c.npz")
    meta, buf, ist = contents(tmp_path / "c.npz")
    meta["config"][key] = value  # JSON writes Infinity, NaN
    with pytest.raises(ConfigError, match=key) as info:
        load_controller(write(tmp_path / "bad.npz", meta, buf, ist))
    assert_clean(info.value, tmp_path / "bad.npz")


# ---- damaged and foreign files ----------------------------------------------------------
def _npz(path: Path, **arrays: Any) -> None:
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def _forged_header(path: Path, good: Path) -> None:
    """A valid file whose buf header claims 10^12 values (its data stays as it was)."""
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(path, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "buf.npy":
                fp = io.BytesIO(data)
                np.lib.format.read_magic(fp)
                np.lib.format.read_array_header_1_0(fp)
                header = io.BytesIO()
                claim = {"descr": "<f8", "fortran_order": False, "shape": (10**12,)}
                np.lib.format.write_array_header_1_0(header, claim)
                data = header.getvalue() + data[fp.tell() :]
            zout.writestr(item, data)


def _garbage(kind: str, path: Path, good: Path) -> None:
    meta, buf, ist = contents(good)
    raw = good.read_bytes()
    rng = np.random.default_rng(len(kind))
    if kind == "random bytes":
        path.write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind.startswith("truncated"):
        path.write_bytes(raw[: int(len(raw) * float(kind.split()[1]))])
    elif kind == "text":
        path.write_text("C = [[1, 2], [3, 4]]\n")
    elif kind == "npy":
        np.save(path.with_suffix(".npy"), buf)
        path.with_suffix(".npy").rename(path)
    elif kind == "zip of other files":
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("readme.txt", "hello")
    elif kind == "missing ist":
        _npz(path, buf=buf, meta=np.array(json.dumps(meta)))
    elif kind == "missing meta":
        _npz(path, buf=buf, ist=ist)
    elif kind == "ist int32":
        _npz(path, buf=buf, ist=ist.astype(np.int32), meta=np.array(json.dumps(meta)))
    elif kind == "buf 2-d":
        _npz(path, buf=buf[None], ist=ist, meta=np.array(json.dumps(meta)))
    elif kind == "buf big-endian":
        _npz(path, buf=buf.astype(">f8"), ist=ist, meta=np.array(json.dumps(meta)))
    elif kind == "pickled meta":
        _npz(path, buf=buf, ist=ist, meta=np.array([meta], dtype=object))
    elif kind == "meta not json":
        _npz(path, buf=buf, ist=ist, meta=np.array("{rule: sox"))
    elif kind == "meta a list":
        _npz(path, buf=buf, ist=ist, meta=np.array("[1, 2]"))
    elif kind == "format 2":
        write(path, {**meta, "format": 2}, buf, ist)
    elif kind == "rule sux":
        write(path, {**meta, "rule": "sux"}, buf, ist)
    elif kind == "rule a list":
        write(path, {**meta, "rule": ["sox"]}, buf, ist)
    elif kind == "no rule, no class":
        write(path, {k: v for k, v in meta.items() if k not in ("rule", "class")}, buf, ist)
    elif kind == "missing n_motors":
        write(path, {k: v for k, v in meta.items() if k != "n_motors"}, buf, ist)
    elif kind == "n_sensors 1e6":
        write(path, {**meta, "n_sensors": 10**6}, buf, ist)
    elif kind == "n_sensors a float":
        write(path, {**meta, "n_sensors": 3.0}, buf, ist)
    elif kind == "config a list":
        write(path, {**meta, "config": [1]}, buf, ist)
    elif kind == "unknown setting":
        write(path, {**meta, "config": {**meta["config"], "epsilon": 1}}, buf, ist)
    elif kind == "seed -1":
        write(path, {**meta, "seed": -1}, buf, ist)
    elif kind == "rng damaged":
        write(path, {**meta, "rng": {**meta["rng"], "bit_generator": "MT19937"}}, buf, ist)
    elif kind == "rng state negative":
        rng_state = {**meta["rng"], "state": {**meta["rng"]["state"], "state": -1}}
        write(path, {**meta, "rng": rng_state}, buf, ist)
    elif kind == "forged header":
        _forged_header(path, good)
    elif kind == "a directory":
        path.mkdir()
    elif kind == "missing":
        pass
    else:
        raise AssertionError(kind)


GARBAGE = [
    "random bytes",
    "empty",
    "truncated 0.3",
    "truncated 0.6",
    "truncated 0.99",
    "text",
    "npy",
    "zip of other files",
    "missing ist",
    "missing meta",
    "ist int32",
    "buf 2-d",
    "buf big-endian",
    "pickled meta",
    "meta not json",
    "meta a list",
    "format 2",
    "rule sux",
    "rule a list",
    "no rule, no class",
    "missing n_motors",
    "n_sensors 1e6",
    "n_sensors a float",
    "config a list",
    "unknown setting",
    "seed -1",
    "rng damaged",
    "rng state negative",
    "forged header",
    "a directory",
    "missing",
]


@pytest.mark.parametrize("kind", GARBAGE)
def test_damaged_or_foreign_files_give_one_clear_error(tmp_path, kind):
    """Never a traceback of numpy or zipfile internals, never MemoryError or a crash:
    one line of ours naming the file and what is wrong."""
    good = tmp_path / "good.npz"
    build("sox").save(good)
    path = tmp_path / "bad.npz"
    _garbage(kind, path, good)
    refused(path)


def test_forged_header_is_refused_before_reading(tmp_path):
    good = tmp_path / "good.npz"
    build("homeokinetic").save(good)
    _forged_header(tmp_path / "bad.npz", good)
    refused(tmp_path / "bad.npz", "claims 8000000000000 bytes")


def test_load_checks_what_the_caller_expects(tmp_path):
    """A restored run hands the controller's compiled step arrays of the run's sizes: a
    file of other dimensions must be refused before that (the kernel does not check)."""
    path = tmp_path / "c.npz"
    build("sox").save(path)
    assert load_controller(path, rule="sox", n_sensors=N, n_motors=M).n_motors == M
    for kw in ({"rule": "dep"}, {"n_sensors": N + 1}, {"n_motors": 1}):
        with pytest.raises(HomeokinesisError, match=f"has {next(iter(kw))} = ") as info:
            load_controller(path, **kw)
        assert_clean(info.value, path)


def test_a_compressed_archive_loads(tmp_path):
    a = build("dep")
    a.save(tmp_path / "c.npz")
    meta, buf, ist = contents(tmp_path / "c.npz")
    np.savez_compressed(tmp_path / "z.npz", buf=buf, ist=ist, meta=np.array(json.dumps(meta)))
    b = load_controller(tmp_path / "z.npz")
    x = np.array([0.1, -0.2, 0.3])
    assert np.array_equal(a.step(x), b.step(x))


# ---- set_param -------------------------------------------------------------------------
BAD_VALUES = [
    # (setup, setting, value, what the message says)
    ("homeokinetic", "eps_c", float("inf"), "finite"),
    ("homeokinetic", "eps_c", float("-inf"), "finite"),
    ("homeokinetic", "eps_a", float("nan"), "finite"),
    ("homeokinetic", "learn_after", 10**400, "finite"),
    ("homeokinetic", "eps_c", -1.0, "out of range"),
    ("homeokinetic", "singular_rcond", 1e308, "out of range"),
    ("homeokinetic", "solve", "lu", "choose one of"),
    ("homeokinetic", "eps_c", "fast", "expected a number"),
    ("homeokinetic", "eps_c", 1 + 0j, "expected a number"),
    ("homeokinetic", "eps_c", None, "expected a number"),
    ("homeokinetic", "eps_c", [0.1], "expected a number"),
    ("homeokinetic", "learn_after", 2.5, "expected an integer"),
    ("homeokinetic", "skip_nonfinite", 1, "expected true or false"),
    ("sox", "damping", float("inf"), "finite"),
    ("sox", "creativity", 1e308, "out of range"),  # gave NaN motors
    ("sox", "harmony", -1e308, "out of range"),  # gave NaN in C
    ("sox", "damping", 1e308, "out of range"),  # gave NaN in S
    ("sox", "clip_controller", 1e308, "out of range"),  # gave NaN motors
    ("sox", "pseudo", 4, "choose one of"),
    ("sox", "s4delay", 10, "out of range"),
    ("dep", "eps_h", float("inf"), "finite"),
    ("dep", "synboost", 1e308, "out of range"),  # gave NaN motors
    ("dep", "regularization", 1e308, "out of range"),
    ("dep", "timedist", 149.0, "timedist"),
    ("dep", "kappa", 3.0, "variant 'deprl'"),
    ("deprl", "kappa", 1e308, "out of range"),  # gave NaN motors
    ("deprl", "time_dist", 28, "buffer_size"),
]


@pytest.mark.parametrize(("name", "key", "value", "needle"), BAD_VALUES)
def test_set_param_refuses_what_the_settings_refuse(name, key, value, needle):
    ctrl = build(name, steps=15)
    before = snapshot(ctrl)
    with pytest.raises(ConfigError, match=needle) as info:
        ctrl.set_param(key, value)
    assert_clean(info.value)
    assert key in str(info.value)
    assert_unchanged(ctrl, before)
    # the same value is refused at construction: one mechanism decides
    rule, kw = SETUPS[name]
    with pytest.raises(ConfigError):
        make_controller(rule, N, M, **{**kw, key: value})


@pytest.mark.parametrize(
    ("name", "key"),
    [
        ("homeokinetic", "s4delay"),
        ("homeokinetic", "s4avg"),
        ("homeokinetic", "init_a_gains"),
        ("homeokinetic", "rule"),
        ("sox", "init_feedback_strength"),
        ("dep", "variant"),
        ("deprl", "buffer_size"),
    ],
)
def test_set_param_refuses_settings_fixed_for_the_run(name, key):
    ctrl = build(name, steps=15)
    before = snapshot(ctrl)
    value = getattr(ctrl.config, key)  # even the current value: it cannot be set
    with pytest.raises(ConfigError, match=f"{key} cannot change during a run") as info:
        ctrl.set_param(key, value)
    assert_clean(info.value)
    can = ctrl.changeable_settings()
    assert key not in can and "skip_nonfinite" in can
    assert ", ".join(can) in str(info.value)  # lists what can change
    assert_unchanged(ctrl, before)


def test_set_param_unknown_names_list_what_can_change():
    ctrl = build("dep", steps=5)
    with pytest.raises(ConfigError, match="unknown setting 'epsh'.*valid keys.*eps_h") as info:
        ctrl.set_param("epsh", 0.1)
    assert_clean(info.value)
    assert "variant" not in str(info.value).split("valid keys")[1]


@pytest.mark.parametrize("name", NAMES)
def test_set_param_accepts_valid_values(name):
    ctrl = build(name, steps=15)
    key = "eps_c" if SETUPS[name][0] != "dep" else "s4avg"
    value = 0.3 if key == "eps_c" else 3
    ctrl.set_param(key, value)
    assert getattr(ctrl.config, key) == value
    rule, kw = SETUPS[name]
    fresh = make_controller(rule, N, M, **{**kw, key: value})
    assert np.array_equal(ctrl._par, fresh._par)


# ---- complex input ---------------------------------------------------------------------
COMPLEX = [
    np.zeros(N, dtype=complex),  # imaginary part 0: still refused, not cut
    np.array([0.1 + 0.5j, 0.0, 0.2]),
    [0.1, 0.2j, 0.3],
    np.array([0.1, 0.2j, 0.3], dtype=object),
    np.zeros(N, dtype=np.complex64),
]


@pytest.mark.parametrize("name", NAMES)
def test_complex_input_is_refused_not_truncated(name):
    ctrl = build(name, steps=15)
    before = snapshot(ctrl)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a ComplexWarning means a truncation
        for x in COMPLEX:
            for call in (ctrl.step, ctrl.step_no_learning):
                with pytest.raises(SensorError, match="complex|not numeric"):
                    call(x)
            with pytest.raises(SensorError, match="complex|not numeric"):
                ctrl.step(x, np.empty(M))
            with pytest.raises(SensorError, match="complex|not numeric"):
                ctrl.set_sent_motors(np.resize(np.asarray(x), M))
    assert_unchanged(ctrl, before)


@pytest.mark.parametrize("rule", ["homeokinetic", "sox", "dep"])
def test_batched_refuses_complex_and_non_numeric_input(rule):
    b = Batched(rule, 3, N, M, seed=1)
    b.step(np.zeros((3, N)))
    buf, ist = b._buf.copy(), b._ist.copy()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for X in (
            np.zeros((3, N), dtype=complex),
            [[0.1j] * N] * 3,
            np.zeros((3, N), dtype=object) + 1j,
            np.full((3, N), "a"),
            [[0.1, 0.2], [0.3]],  # ragged
        ):
            for call in (b.step, b.step_no_learning):
                with pytest.raises(SensorError):
                    call(X)
    assert np.array_equal(b._buf, buf) and np.array_equal(b._ist, ist)


def test_energy_now_and_initial_matrices_refuse_complex():
    c = Homeokinetic(2, 2, seed=0)
    c.step(np.zeros(2))
    with pytest.raises(SensorError, match="complex"):
        c.energy_now(np.array([0.1j, 0.0]))
    with pytest.raises(ConfigError, match="C is complex"):
        Homeokinetic(2, 2, init="explicit", C=np.eye(2) * 1j, A=np.eye(2))
