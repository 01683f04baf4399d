"""Property tests (hypothesis): whatever a caller or a file gives a controller, the answer
is bounded motors or one clear error of ours with nothing changed; never a crash, NaN
motors or another exception type (issue 12).

Finite sensor values are drawn within +-1e300: near the float limit (|x| > ~9e307) the
smoothing x_s + (x - x_s) / s4avg of s4avg > 1 overflows to Inf, a limit of the
arithmetic that these tests do not hide but leave to the sensor scaling.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import zipfile
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from homeokinesis import ConfigError, HomeokinesisError, SensorError
from homeokinesis.controllers import load_controller

from .test_faults import NAMES, M, N, assert_clean, build, snapshot

FAST = settings(
    max_examples=120,
    deadline=None,
    database=None,  # no .hypothesis folder in the checkout; a failure prints its example
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

SPECIAL = [math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, 1e300, -1e300]
FLOATS = st.floats(-1e300, 1e300) | st.sampled_from(SPECIAL)


def _elements(dtype: np.dtype) -> st.SearchStrategy:
    if dtype == np.float64:
        return FLOATS
    if dtype.kind == "O":
        return st.one_of(
            FLOATS, st.integers(), st.none(), st.text(max_size=3), st.complex_numbers()
        )
    return hnp.from_dtype(dtype)


DTYPES = st.sampled_from(
    [
        np.dtype(d)
        for d in (
            np.bool_,
            np.int8,
            np.int64,
            np.uint64,
            np.float16,
            np.float32,
            np.float64,
            np.float64,  # the common case, twice as often
            np.complex64,
            np.complex128,
            object,
            "U3",
            "S3",
        )
    ]
)
SHAPES = st.one_of(
    st.just((N,)),
    st.just(()),
    st.just((M,)),
    st.just((N, 1)),
    hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=5),
)


@st.composite
def sensor_input(draw: st.DrawFn) -> Any:
    """Anything a caller might pass as x: arrays of any dtype and shape, lists, junk."""
    kind = draw(st.sampled_from(["array", "array", "array", "list", "scalar", "junk"]))
    if kind == "array":
        dtype = draw(DTYPES)
        return draw(hnp.arrays(dtype, draw(SHAPES), elements=_elements(dtype)))
    if kind == "list":
        size = draw(st.sampled_from([N, N, M, 0, N + 1]))
        item = st.one_of(FLOATS, st.integers(-(2**70), 2**70), st.complex_numbers(), st.none())
        return draw(st.lists(item, min_size=size, max_size=size))
    if kind == "scalar":
        return draw(st.one_of(FLOATS, st.integers(), st.complex_numbers()))
    return draw(st.sampled_from([None, "0.1 0.2 0.3", b"abc", {"x": 1}, object()]))


def _state(ctrl: Any) -> tuple[Any, ...]:
    return (*snapshot(ctrl), {k: v.copy() for k, v in ctrl.params().items()})


def _same(ctrl: Any, before: tuple[Any, ...]) -> bool:
    config, buf, ist, par, params = before
    return (
        ctrl.config == config
        and np.array_equal(ctrl._buf, buf, equal_nan=True)
        and np.array_equal(ctrl._ist, ist)
        and np.array_equal(ctrl._par, par)
        and all(np.array_equal(v, params[k], equal_nan=True) for k, v in ctrl.params().items())
    )


def _bounded(y: Any) -> bool:
    return (
        isinstance(y, np.ndarray)
        and y.shape == (M,)
        and bool(np.all(np.isfinite(y)) and np.all(np.abs(y) <= 1.0))
    )


# ---- step ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
@FAST
@given(
    inputs=st.lists(sensor_input(), min_size=1, max_size=4),
    calls=st.lists(st.sampled_from(["step", "step_out", "no_learning"]), min_size=4, max_size=4),
    skip=st.booleans(),
)
def test_step_gives_bounded_motors_or_a_sensor_error(name, inputs, calls, skip):
    ctrl = build(name, steps=12)
    ctrl.set_param("skip_nonfinite", skip)
    for x, call in zip(inputs, calls):
        before = _state(ctrl)
        try:
            if call == "step":
                y = ctrl.step(x)
            elif call == "step_out":
                y = ctrl.step(x, np.empty(M))
            else:
                y = ctrl.step_no_learning(x)
        except SensorError as exc:
            assert_clean(exc)
            assert _same(ctrl, before), "a refused input changed the state"
            continue
        assert _bounded(y), (x, y)


# ---- load ------------------------------------------------------------------------------
@FAST
@given(raw=st.binary(max_size=2000) | st.binary(min_size=22, max_size=400).map(lambda b: b"PK" + b))
def test_random_bytes_are_refused(tmp_path, raw):
    path = tmp_path / "random.npz"
    path.write_bytes(raw)
    with pytest.raises(HomeokinesisError) as info:
        load_controller(path)
    assert_clean(info.value, path)


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> dict[str, tuple[bytes, dict[str, Any], np.ndarray, np.ndarray]]:
    """Per setup: the bytes of a saved file and its (meta, buf, ist)."""
    folder = tmp_path_factory.mktemp("saved")
    out = {}
    for name in NAMES:
        build(name, steps=40).save(folder / f"{name}.npz")
        with np.load(folder / f"{name}.npz") as f:
            arrays = json.loads(str(f["meta"])), f["buf"].copy(), f["ist"].copy()
        out[name] = ((folder / f"{name}.npz").read_bytes(), *arrays)
    return out


def _load_and_step(path: Any, finite: bool) -> None:
    """Load ``path``: a clean error, or a controller that steps (with bounded motors
    where ``finite``: a file whose floats were not edited)."""
    try:
        ctrl = load_controller(path)
    except HomeokinesisError as exc:
        assert_clean(exc, path)
        return
    x = np.linspace(-0.5, 0.5, ctrl.n_sensors)
    for t in range(20):
        y = ctrl.step(x + 0.01 * t)
        assert y.shape == (ctrl.n_motors,) and not np.any(np.abs(y) > 1.0)
        if finite:
            assert np.all(np.isfinite(y))


@pytest.mark.parametrize("name", NAMES)
@FAST
@given(data=st.data())
def test_corrupted_bytes_are_refused_or_load_cleanly(tmp_path, saved, name, data):
    raw = bytearray(saved[name][0])
    how = data.draw(st.sampled_from(["flip", "truncate", "insert"]))
    if how == "flip":
        for _ in range(data.draw(st.integers(1, 8))):
            raw[data.draw(st.integers(0, len(raw) - 1))] = data.draw(st.integers(0, 255))
    elif how == "truncate":
        raw = raw[: data.draw(st.integers(0, len(raw) - 1))]
    else:
        at = data.draw(st.integers(0, len(raw)))
        raw[at:at] = data.draw(st.binary(min_size=1, max_size=16))
    path = tmp_path / "corrupt.npz"
    path.write_bytes(bytes(raw))
    _load_and_step(path, finite=True)


JSON = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(-(2**70), 2**70),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=6),
    ),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=5,
)
INTS = st.integers(-(2**63), 2**63 - 1) | st.integers(-3, 300)


def _leaves(d: Any, path: tuple = ()) -> list[tuple]:
    if isinstance(d, dict) and d:
        return [p for k, v in d.items() for p in _leaves(v, (*path, k))]
    return [path]


@pytest.mark.parametrize("name", NAMES)
@FAST
@given(data=st.data())
def test_edited_contents_are_refused_or_load_cleanly(tmp_path, saved, name, data):
    """Edits that keep the archive valid (so its CRCs pass): integers of ist, floats of
    buf, any value at any place of the metadata."""
    _, meta, buf, ist = saved[name]
    meta, buf, ist = json.loads(json.dumps(meta)), buf.copy(), ist.copy()
    floats_edited = False
    for _ in range(data.draw(st.integers(1, 3))):
        where = data.draw(st.sampled_from(["ist", "ist", "buf", "meta"]))
        if where == "ist":
            ist[data.draw(st.integers(0, ist.size - 1))] = data.draw(INTS)
        elif where == "buf":
            buf[data.draw(st.integers(0, buf.size - 1))] = data.draw(st.floats())
            floats_edited = True
        else:
            leaf = data.draw(st.sampled_from(_leaves(meta)))
            node = meta
            for key in leaf[:-1]:
                node = node[key]
            node[leaf[-1]] = data.draw(JSON)
            floats_edited = floats_edited or leaf[:1] == ("config",)
    path = tmp_path / "edited.npz"
    text = json.dumps(meta)
    with zipfile.ZipFile(path, "w") as z:
        for key, arr in (("buf", buf), ("ist", ist), ("meta", np.array(text))):
            fp = io.BytesIO()
            np.save(fp, arr)
            z.writestr(f"{key}.npy", fp.getvalue())
    _load_and_step(path, finite=not floats_edited)


# ---- save, load, continue ---------------------------------------------------------------
OPS = st.one_of(
    st.tuples(st.just("step"), st.lists(st.floats(-3, 3), min_size=N, max_size=N)),
    st.tuples(st.just("step"), st.lists(FLOATS, min_size=N, max_size=N)),
    st.tuples(st.just("no_learning"), st.lists(st.floats(-3, 3), min_size=N, max_size=N)),
    st.tuples(st.just("sent"), st.lists(st.floats(-3, 3), min_size=M, max_size=M)),
    st.tuples(st.just("skip"), st.booleans()),
)


@pytest.mark.parametrize("name", NAMES)
@FAST
@given(ops=st.lists(OPS, max_size=40), seed=st.integers(0, 3))
def test_whatever_a_controller_saves_loads_and_continues_bit_for_bit(tmp_path, name, ops, seed):
    """The load checks never refuse a state the controller reached itself."""
    ctrl = build(name, steps=seed * 7, seed=seed)
    for op, arg in ops:
        try:
            if op == "step":
                ctrl.step(np.array(arg))
            elif op == "no_learning":
                ctrl.step_no_learning(np.array(arg))
            elif op == "sent":
                ctrl.set_sent_motors(np.array(arg))
            else:
                ctrl.set_param("skip_nonfinite", arg)
        except HomeokinesisError:  # NaN input, or set_sent_motors before any step
            pass
    path = tmp_path / "c.npz"
    ctrl.save(path)
    back = load_controller(path)
    assert back.config == ctrl.config
    for t in range(5):
        x = np.full(N, 0.1 * t) - 0.2
        assert np.array_equal(ctrl.step(x), back.step(x))
    assert np.array_equal(ctrl._buf, back._buf, equal_nan=True)
    assert np.array_equal(ctrl._ist, back._ist)


# ---- set_param ---------------------------------------------------------------------------
VALUES = st.one_of(
    st.floats(),
    st.sampled_from([1e308, -1e308, 1e6, -1e6, 0.0, 1.0, 0.5, 2.0, 10.0]),
    st.integers(-5, 200),
    st.integers(),
    st.booleans(),
    st.text(max_size=8),
    st.sampled_from(["exact", "tikhonov", "log", "norm", "deprl", "global", "identity"]),
    st.none(),
    st.complex_numbers(),
    st.lists(st.floats(-2, 2), max_size=3).map(tuple),
)


@pytest.mark.parametrize("name", NAMES)
@FAST
@given(data=st.data())
def test_set_param_takes_valid_settings_and_refuses_others_changing_nothing(name, data):
    ctrl = build(name, steps=12)
    fields = [f.name for f in dataclasses.fields(ctrl.config)]
    key = data.draw(st.sampled_from([*fields, "eps", "Eps_c", ""]))
    value = data.draw(VALUES)
    before = _state(ctrl)
    try:
        ctrl.set_param(key, value)
    except ConfigError as exc:
        assert_clean(exc)
        assert _same(ctrl, before), "a refused setting changed the state"
        return
    # accepted: exactly what the settings class accepts, and the rule still works
    assert key in ctrl.changeable_settings()
    assert ctrl.config == dataclasses.replace(before[0], **{key: value})
    rng = np.random.default_rng(0)
    for _ in range(30):
        assert _bounded(ctrl.step(rng.uniform(-1, 1, N)))
