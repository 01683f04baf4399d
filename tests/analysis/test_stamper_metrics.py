"""The stamper's oscillation measures on signals with known answers."""

import numpy as np

from homeokinesis.analysis.stamper import (
    OSC_THRESHOLD,
    dominant_frequency,
    onset_in,
    window_amplitude,
)


def test_window_amplitude_of_a_sine_is_its_amplitude():
    t = np.arange(1000) * 0.01
    x = np.column_stack((0.3 * np.sin(2 * np.pi * 2.0 * t), 0.1 * np.sin(2 * np.pi * 3.0 * t)))
    amp = window_amplitude(x, 100)
    assert amp.shape == (901,)
    np.testing.assert_allclose(amp, 0.3, atol=0.005)


def test_onset_is_after_the_last_calm_window_of_the_phase():
    amp = np.full(1000, 0.5)
    amp[:200] = 0.01
    amp[600:650] = OSC_THRESHOLD  # a calm dip: at the threshold counts as calm
    window = 100
    assert onset_in(amp, 0, 1100, window) == 650
    assert onset_in(amp, 0, 500, window) == 200
    assert onset_in(amp, 300, 650, window) == 300  # windows 300..550 all rock
    calm_end = amp.copy()
    calm_end[900:] = 0.0
    assert onset_in(calm_end, 0, 1000, window) is None  # the last window is calm
    assert onset_in(amp, 0, 50, window) is None  # shorter than a window


def test_dominant_frequency_finds_the_peak():
    t = np.arange(3000) * 0.01
    x = np.column_stack((np.sin(2 * np.pi * 1.7 * t), 0.2 * np.sin(2 * np.pi * 4.0 * t)))
    x += 0.05 * np.random.default_rng(0).normal(size=x.shape)
    f = dominant_frequency(x, 0.01)
    assert abs(f - 1.7) <= 1 / 30  # the resolution of 30 s of signal
