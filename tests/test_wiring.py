"""Sensor and motor noise between robot and controller."""

import numpy as np
import pytest

from homeokinesis import Homeokinetic
from homeokinesis.wiring import Noise, NoiseConfig, Wiring, WiringConfig


def _samples(kind, steps=20000, **kw):
    noise = Noise(3, NoiseConfig(kind=kind, **kw), np.random.default_rng(0))
    return np.array([noise.sample().copy() for _ in range(steps)])


def test_white_uniform_is_bounded_and_flat():
    s = _samples("white-uniform", strength=0.1)
    assert s.min() >= -0.1 and s.max() <= 0.1
    assert s.std() == pytest.approx(0.1 / np.sqrt(3), rel=0.03)


def test_white_normal_has_the_strength_as_deviation():
    s = _samples("white-normal", strength=0.2)
    assert s.std() == pytest.approx(0.2, rel=0.03)


def test_coloured_uniform_follows_its_recursion():
    tau, strength = 0.05, 0.1
    cfg = NoiseConfig(kind="coloured-uniform", strength=strength, tau=tau)
    a = Noise(2, cfg, np.random.default_rng(5))
    u_rng = np.random.default_rng(5)
    m = np.zeros(2)
    for _ in range(100):
        u = u_rng.random(2)
        m = m + np.sqrt(tau) * strength * (2 * u - 1) - tau * m
        np.testing.assert_allclose(a.sample(), m, rtol=1e-12, atol=1e-15)
    s = _samples("coloured-uniform", strength=strength, tau=tau)
    lag1 = np.corrcoef(s[:-1, 0], s[1:, 0])[0, 1]
    assert lag1 > 0.9  # coloured: strongly correlated from step to step


def test_noise_state_continues_the_stream():
    a = Noise(4, NoiseConfig(kind="coloured-uniform"), np.random.default_rng(1))
    for _ in range(10):
        a.sample()
    b = Noise(4, NoiseConfig(kind="coloured-uniform"), np.random.default_rng(99))
    b.set_state(a.state())
    for _ in range(10):
        assert np.array_equal(a.sample(), b.sample())


def test_wiring_tells_the_controller_the_motors_sent():
    cfg = WiringConfig(
        sensor_noise=NoiseConfig(kind="none"),
        motor_noise=NoiseConfig(kind="white-uniform", strength=0.3),
    )
    ctrl = Homeokinetic(3, 3, seed=0)
    wiring = Wiring(ctrl, cfg, np.random.default_rng(0))
    y_sent = wiring.step(np.full(3, 0.1))
    stored = ctrl._history("ysent", 3, 1)
    np.testing.assert_array_equal(stored, y_sent)
    assert not np.allclose(y_sent, np.tanh(ctrl.C @ np.full(3, 0.1) + ctrl.h))
