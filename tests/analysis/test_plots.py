"""make_plots writes the paper's figures as non-empty PNGs, and skips what it cannot draw."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from homeokinesis.analysis.plots import make_plots
from tests.analysis.conftest import agent_meta, run_meta, write_run
from tests.analysis.figures import content_problem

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


# --- figures that show something -------------------------------------------------------


@pytest.fixture
def smooth_run(tmp_path: Path) -> Path:
    """A run of 20 000 steps whose 3 channels oscillate (period 100 steps) from step 500
    on, named in meta.json, with a start-up outlier in a params vector (DEP's normmot)."""
    n, every = 20_000, 10
    t = np.arange(n, dtype=np.int64)
    amp = np.clip((t - 500) / 500, 0.0, 1.0) * 0.8 + 0.01
    signals = {"step": t, "time": t * 0.01}
    for i in range(3):
        wave = amp * np.sin(2 * np.pi * t / 100 + i)
        signals[f"b0/x{i}"], signals[f"b0/y{i}"] = wave, np.tanh(1.2 * wave)
    ps = t[::every]
    params = {"step": ps}
    for i in range(3):
        for j in range(3):
            params[f"b0/C{i}_{j}"] = (1.0 if i == j else 0.05) * (1 - np.exp(-ps / 2000))
            params[f"b0/A{i}_{j}"] = np.full(len(ps), float(i == j))
        norm = 1.0 + 0.1 * np.sin(ps / 300 + i)
        norm[0] = 1.5e12
        params[f"b0/normmot{i}"] = norm
        params[f"b0/b{i}"] = np.zeros(len(ps))
    agent = agent_meta("b0", "mystery", 3, [])
    agent["channel_names"] = ["hip_motor", "knee_motor", "ankle_motor"]
    agent["sensor_names"] = ["hip_angle", "knee_angle", "ankle_angle"]
    meta = run_meta([agent], n)
    meta["param_log_every"] = every
    run = write_run(tmp_path / "smooth", meta, signals, params, chunk_rows=10_000)
    (run / "metrics.json").write_text(json.dumps({"agents": {"b0": {"motion_onset_step": 600}}}))
    return run


def test_every_figure_shows_lines_not_a_band(smooth_run):
    paths = make_plots(smooth_run)
    assert {p.name for p in paths} >= {"sensors_motors.png", "parameters.png", "figure6.png"}
    assert [problem for p in paths if (problem := content_problem(p))] == []


def test_the_content_check_fails_on_a_band_and_on_blank_axes(tmp_path):
    from homeokinesis.analysis.plots import _new, _save, _series

    t = np.arange(200_000)
    fig = _new(1, 1, (10, 4))
    for i in range(5):  # the figure of issue 22: every step of a noisy signal
        _series(fig.axes[0], t, np.random.default_rng(i).uniform(-1, 1, len(t)), f"C{i}", label="")
    band = _save(fig, tmp_path / "band.png")
    assert "solid band" in content_problem(band)
    blank = _save(_new(1, 1, (10, 4)), tmp_path / "blank.png")
    assert "blank" in content_problem(blank)


def test_sensors_and_motors_show_three_windows_named_by_meta(smooth_run):
    import matplotlib.figure

    from homeokinesis.analysis import plots

    seen = {}
    save = plots._save

    def keep(fig: matplotlib.figure.Figure, path: Path) -> Path:
        seen[path.name] = fig
        return save(fig, path)

    plots._save = keep
    try:
        make_plots(smooth_run)
    finally:
        plots._save = save
    fig = seen["sensors_motors.png"]
    windows_ax, whole, _motors, _ = fig.axes  # in the order made: a kind at a time
    assert [t.get_text() for t in windows_ax.texts] == [
        "early: steps 0-299",
        "onset (step 600): steps 450-749",
        "late: steps 19700-19999",
    ]
    # the x labels are the steps of each window (round ones, inside it)
    ticks = [int(t.get_text()) for t in windows_ax.get_xticklabels()]
    assert ticks and ticks == sorted(ticks) and all(t % 50 == 0 for t in ticks)
    assert any(0 < t < 299 for t in ticks) and any(19700 < t < 19999 for t in ticks)
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    labels = [[t.get_text() for t in leg.get_texts()] for leg in legends]
    assert labels == [
        ["hip_angle", "knee_angle", "ankle_angle"],
        ["hip_motor", "knee_motor", "ankle_motor"],
    ]
    for leg in legends:  # outside the axes, on their right
        box = leg.get_window_extent(fig.canvas.get_renderer())
        assert box.x0 >= leg.axes.get_window_extent().x1
    # the whole-run rows: each channel's min and max per bin, at most RUN_BINS points
    assert len(whole.lines) == 3  # a channel's max, a break, its min backwards
    assert all(len(ln.get_xdata()) <= 2 * plots.RUN_BINS + 1 for ln in whole.lines)
    top = max(np.nanmax(ln.get_ydata()) for ln in whole.lines)
    bottom = min(np.nanmin(ln.get_ydata()) for ln in whole.lines)
    assert top == pytest.approx(0.81, abs=0.01) and bottom == pytest.approx(-0.81, abs=0.01)
    # parameters: labelled axes, the outlier left out of the y range and named
    par = {
        ax.get_title().split(" ")[0]: ax for ax in seen["parameters.png"].axes if ax.get_visible()
    }
    assert (
        par["normmot"].get_ylim()[1] < 2
        and "off scale: 1.5e+12 at step 0" in par["normmot"].get_title()
    )
    assert "every entry 0 throughout" in par["b"].get_title()
    assert all(ax.get_ylabel() and ax.get_xlabel() == "control step" for ax in par.values())


def test_windows_at_documented_moments():
    from homeokinesis.analysis.plots import WINDOW_STEPS, windows

    t = np.arange(20_000)
    w = WINDOW_STEPS
    assert windows(t, 5000) == [
        ("early", 0, w),
        ("onset (step 5000)", 5000 - w // 2, 5000 + w - w // 2),
        ("late", 20_000 - w, 20_000),
    ]
    assert windows(t, None)[1][0] == "middle (no onset found)"
    assert windows(t, 20)[0][0] == "early (onset at step 20)" and windows(t, 20)[1][0] == "middle"
    assert windows(t[: 2 * w], 20) == [("whole run", 0, 2 * w)]
    assert windows(t[1000:], 1400)[1][1] == 1000 + w  # never overlapping the early window
