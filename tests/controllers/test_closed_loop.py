"""Closed loop on a synthetic linear plant: the loop tunes itself towards criticality."""

import numpy as np
import pytest

from homeokinesis import Homeokinetic


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_linear_plant_tunes_to_criticality_and_learns_the_model(seed):
    n = 5
    rng = np.random.default_rng(seed)
    M = 0.8 * np.eye(n) + 0.02 * rng.uniform(-1, 1, size=(n, n))
    ctrl = Homeokinetic(n, n, seed=seed, init="small-random", init_c_scale=0.02)
    x = np.zeros(n)
    rho = []
    a_err_20k = None
    c_max = 0.0
    for t in range(100_000):
        y = ctrl.step(x)
        x = M @ y + 0.05 * rng.uniform(-1, 1, size=n)
        if t == 0 or t % 500 == 499:
            rho.append(ctrl.inspect()["L_spectral_radius"])
            c_max = max(c_max, float(np.abs(ctrl.C).max()))
        if t == 19_999:
            a_err_20k = float(np.abs(ctrl.A - M).max())
            reached = max(rho)
    assert rho[0] < 0.1  # started subcritical
    assert reached > 0.8  # within 20 000 steps
    assert a_err_20k < 0.05
    assert float(np.abs(ctrl.A - M).max()) < 0.05  # and it stays learned
    assert np.isfinite(ctrl.C).all() and np.isfinite(ctrl.A).all()
    assert c_max < 10.0  # bounded
    assert ctrl.rejected_updates == 0
    assert np.median(rho[-40:]) > 0.6  # it stays near the critical regime
