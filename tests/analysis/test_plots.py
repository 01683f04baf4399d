"""make_plots writes the paper's figures as non-empty PNGs, and skips what it cannot draw."""

from __future__ import annotations

import json

from homeokinesis.analysis.plots import make_plots

PNG = b"\x89PNG\r\n\x1a\n"


def _check(paths, run_dir, names):
    assert sorted(p.name for p in paths) == sorted(names)
    for p in paths:
        assert p.parent == run_dir / "plots"
        data = p.read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000


def test_snake_run_gets_all_figures(snake_run):
    paths = make_plots(snake_run)
    _check(
        paths,
        snake_run,
        ["figure6.png", "figure7.png", "figure8.png", "parameters.png", "sensors_motors.png"],
    )


def test_several_agents_and_an_unknown_first_robot(multi_run):
    paths = make_plots(multi_run)
    _check(
        paths,
        multi_run,
        ["figure6.png", "figure7.png", "figure8.png", "parameters.png", "sensors_motors.png"],
    )
    # an unknown robot first, without params: only what its data allow
    meta_path = multi_run / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["agents"] = meta["agents"][2:]
    meta_path.write_text(json.dumps(meta))
    for f in (multi_run / "timeseries").glob("params-*"):
        f.unlink()
    for f in (multi_run / "plots").iterdir():
        f.unlink()
    paths = make_plots(multi_run)
    _check(paths, multi_run, ["sensors_motors.png"])


def test_envelope_keeps_the_range_of_a_flipping_signal():
    import numpy as np

    from homeokinesis.analysis.plots import _envelope

    t = np.arange(100_000)
    v = np.where(t % 2 == 0, 1.0, -1.0)
    tt, vv = _envelope(t, v, most=1000)
    assert len(vv) <= 1000 and len(tt) == len(vv)
    assert vv.min() == -1.0 and vv.max() == 1.0 and np.all(np.diff(tt) >= 0)
    short = v[:10]
    assert _envelope(t[:10], short)[1] is short


def test_a_long_series_is_drawn_as_its_band_with_a_line_in_the_legend():
    import numpy as np
    from matplotlib.lines import Line2D

    from homeokinesis.analysis.plots import ENVELOPE_POINTS, _new, _series

    fig = _new(1, 1, (4, 3))
    (ax,) = fig.axes
    t = np.arange(10 * ENVELOPE_POINTS)
    handle = _series(ax, t, np.where(t % 2 == 0, 1.0, -1.0), "C3", label="y₀")
    assert isinstance(handle, Line2D) and handle.get_label() == "y₀" and not ax.lines
    [band] = ax.collections
    assert band.get_datalim(ax.transData).intervaly.tolist() == [-1.0, 1.0]
    short = _series(ax, t[:10], np.zeros(10), "C0", label="x₀")
    assert list(ax.lines) == [short]
