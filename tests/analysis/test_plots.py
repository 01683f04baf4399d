"""make_plots writes the paper's figures as SVG (or PNG and PDF on demand), and skips what
it cannot draw."""

from __future__ import annotations

import json
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import pytest

from homeokinesis.analysis.plots import make_plots
from tests.analysis.conftest import agent_meta, run_meta, write_run
from tests.analysis.figures import content_problem

PNG = b"\x89PNG\r\n\x1a\n"
FIVE = ["figure6", "figure7", "figure8", "parameters", "sensors_motors"]


def _check(paths, run_dir, names, fmt="svg"):
    assert sorted(p.name for p in paths) == sorted(f"{n}.{fmt}" for n in names)
    for p in paths:
        assert p.parent == run_dir / "plots"
        data = p.read_bytes()
        if fmt == "svg":  # well-formed, sized, with drawn paths
            root = ElementTree.fromstring(data)
            assert root.tag == "{http://www.w3.org/2000/svg}svg"
            assert int(root.get("width")) > 300 and int(root.get("height")) > 200
            paths_drawn = root.iter("{http://www.w3.org/2000/svg}path")
            assert sum(len(e.get("d", "")) > 100 for e in paths_drawn) >= 1
        else:
            assert data.startswith(PNG) and len(data) > 10_000


def test_snake_run_gets_all_figures(snake_run):
    _check(make_plots(snake_run), snake_run, FIVE)
    # on demand, the same figures through Matplotlib
    _check(make_plots(snake_run, "png"), snake_run, FIVE, "png")
    pdf = make_plots(snake_run, "pdf")
    assert all(p.read_bytes().startswith(b"%PDF") for p in pdf) and len(pdf) == 5
    with pytest.raises(ValueError, match="choose one of svg, png, pdf"):
        make_plots(snake_run, "jpg")


def test_several_agents_and_an_unknown_first_robot(multi_run):
    _check(make_plots(multi_run), multi_run, FIVE)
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
    _check(paths, multi_run, ["sensors_motors"])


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
    from homeokinesis.analysis.figure import Band, Entry, Figure, Line
    from homeokinesis.analysis.plots import ENVELOPE_POINTS, _series

    (ax,) = Figure(4, 3).grid(1, 1)
    t = np.arange(10 * ENVELOPE_POINTS)
    _series(ax, t, np.where(t % 2 == 0, 1.0, -1.0), "#d62728", label="y₀")
    [band] = ax.items
    assert isinstance(band, Band) and (band.lo.min(), band.hi.max()) == (-1.0, 1.0)
    assert ax.legend == [Entry("y₀", "#d62728")]
    _series(ax, t[:10], np.zeros(10), "#1f77b4", label="x₀")
    assert isinstance(ax.items[-1], Line) and len(ax.items[-1].x) == 10


def test_svg_keeps_a_flipping_signal_as_its_range_and_breaks_lines_at_nan():
    from homeokinesis.analysis.figure import Figure
    from homeokinesis.analysis.figure.svg import _runs, _thin, to_svg

    t = np.arange(100_000.0)
    v = np.where(t % 2 == 0, 1.0, -1.0)
    xs, ys = _thin(t / 100.0, v)  # 1000 pixel columns of 100 points each
    assert len(xs) == 2000 and set(ys.tolist()) == {-1.0, 1.0}
    runs = _runs(np.arange(5.0), np.array([0.0, 1.0, np.nan, 2.0, 3.0]))
    assert [r[1].tolist() for r in runs] == [[0.0, 1.0], [2.0, 3.0]]
    fig = Figure(4, 3)
    (ax,) = fig.grid(1, 1)
    ax.line(t, v, "#000000")
    root = ElementTree.fromstring(to_svg(fig))
    [d] = [e.get("d") for e in root.iter("{http://www.w3.org/2000/svg}path") if "l" in e.get("d")]
    assert d.count("M") == 1 and len(d.split()) < 4 * 400  # about 2 points a pixel column


def test_nice_ticks_are_round_and_inside():
    from homeokinesis.analysis.figure import nice_ticks

    assert nice_ticks(0, 20_000, 5) == [(float(v), str(v)) for v in range(0, 20_001, 5000)]
    assert [s for _, s in nice_ticks(-1.05, 1.05, 4)] == ["-1.0", "-0.5", "0.0", "0.5", "1.0"]
    assert [s for _, s in nice_ticks(0, 1, 4)] == ["0.00", "0.25", "0.50", "0.75", "1.00"]
    assert nice_ticks(1, 1, 4) == [] and nice_ticks(0, float("nan"), 4) == []
    big = nice_ticks(0, 3e12, 3)
    assert [s for _, s in big] == ["0", "1e+12", "2e+12", "3e+12"]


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
    # the figures as Matplotlib draws their description (the SVGs themselves are checked
    # in Chromium: test_report's browser test)
    paths = make_plots(smooth_run, "png")
    assert {p.name for p in paths} >= {"sensors_motors.png", "parameters.png", "figure6.png"}
    assert [problem for p in paths if (problem := content_problem(p))] == []


def test_the_content_check_fails_on_a_band_and_on_blank_axes(tmp_path):
    from homeokinesis.analysis.figure import Figure, colour, save
    from homeokinesis.analysis.plots import _series

    t = np.arange(200_000)
    fig = Figure(10, 4)
    (ax,) = fig.grid(1, 1)
    for i in range(5):  # the figure of issue 22: every step of a noisy signal
        _series(ax, t, np.random.default_rng(i).uniform(-1, 1, len(t)), colour(i, 5), label="")
    band = save(fig, tmp_path / "band.png", "png")
    assert "solid band" in content_problem(band)
    empty = Figure(10, 4)
    empty.grid(1, 1)
    blank = save(empty, tmp_path / "blank.png", "png")
    assert "blank" in content_problem(blank)


def test_sensors_and_motors_show_three_windows_named_by_meta(smooth_run):
    from homeokinesis.analysis import plots
    from homeokinesis.analysis.figure import Line, Text, legend_columns

    seen = {}
    save = plots.save

    def keep(fig, path, fmt):
        seen[path.stem] = fig
        return save(fig, path, fmt)

    plots.save = keep
    try:
        make_plots(smooth_run)
    finally:
        plots.save = save
    fig = seen["sensors_motors"]
    windows_ax, motors_ax, whole, _ = fig.axes  # the window rows, then the whole-run rows
    assert [t.text for t in windows_ax.items if isinstance(t, Text)] == [
        "early: steps 0-299",
        "onset (step 600): steps 450-749",
        "late: steps 19700-19999",
    ]
    # the x labels are the steps of each window (round ones, inside it)
    ticks = [int(s) for _, s in windows_ax.ticks(windows_ax.limits()[0], "x")]
    assert ticks and ticks == sorted(ticks) and all(t % 50 == 0 for t in ticks)
    assert any(0 < t < 299 for t in ticks) and any(19700 < t < 19999 for t in ticks)
    assert [e.label for e in windows_ax.legend] == ["hip_angle", "knee_angle", "ankle_angle"]
    assert [e.label for e in motors_ax.legend] == ["hip_motor", "knee_motor", "ankle_motor"]
    for ax in (windows_ax, motors_ax):  # outside the panel, on its right, inside the figure
        assert ax.legend_at == "right"
        _, widths = legend_columns(ax, fig.width * 100)
        assert ax.box[2] + 0.01 + sum(widths) / (fig.width * 100) < 1.0
    # the whole-run rows: each channel's min and max per bin, at most RUN_BINS points
    lines = [it for it in whole.items if isinstance(it, Line)]
    assert len(lines) == 3  # a channel's max, a break, its min backwards
    assert all(len(ln.x) <= 2 * plots.RUN_BINS + 1 for ln in lines)
    top = max(np.nanmax(ln.y) for ln in lines)
    bottom = min(np.nanmin(ln.y) for ln in lines)
    assert top == pytest.approx(0.81, abs=0.01) and bottom == pytest.approx(-0.81, abs=0.01)
    # parameters: labelled axes, the outlier left out of the y range and named
    par = {ax.title.split(" ")[0]: ax for ax in seen["parameters"].axes}
    assert (
        par["normmot"].limits()[1][1] < 2 and "off scale: 1.5e+12 at step 0" in par["normmot"].title
    )
    assert "every entry 0 throughout" in par["b"].title
    assert all(ax.ylabel and ax.xlabel == "control step" for ax in par.values())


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


def _absolute(d: str) -> list[tuple[int, int]]:
    """The absolute points, in tenths of a pixel, of path data written by to_svg."""
    out = []
    for run in d.split("M")[1:]:
        head, _, rest = run.partition("l")
        x, y = (int(v) for v in head.split())
        out.append((x, y))
        steps = [int(v) for v in rest.split()] if rest else []
        for dx, dy in zip(steps[::2], steps[1::2]):
            x, y = x + dx, y + dy
            out.append((x, y))
    return out


def test_a_point_far_off_scale_stays_near_the_panel_and_moves_nothing_else():
    """DEP's normmot is 1.5e12 at step 0, outside the panel's limits: its pixel is clamped
    (no integer overflow, no rounding carried into the points after it)."""
    import warnings as w

    from homeokinesis.analysis.figure import Figure
    from homeokinesis.analysis.figure.svg import REACH, to_svg

    for outlier in (1.5e12, 1e200, -1e300):
        fig = Figure(6, 4)
        (ax,) = fig.grid(1, 1, left=0.1, right=0.9, bottom=0.1, top=0.9)
        t = np.arange(100.0)
        y = 1 + 0.5 * np.sin(t / 5)
        y[0] = outlier
        ax.line(t, y, "#000000")
        ax.ylim = (0.0, 2.0)
        with w.catch_warnings():
            w.simplefilter("error")  # no "invalid value encountered in cast"
            text = to_svg(fig)
        root = ElementTree.fromstring(text)
        [d] = [
            e.get("d") for e in root.iter("{http://www.w3.org/2000/svg}path") if "l" in e.get("d")
        ]
        pts = _absolute(d)
        top, bottom, h = 0.1 * 400 * 10, 0.9 * 400 * 10, 0.8 * 400 * 10
        assert all(top - REACH * h - 1 <= py <= bottom + REACH * h + 1 for _, py in pts)
        # the second point exactly where the data put it: y 1 + 0.5 sin(0.2) of 0..2
        expect = bottom - (1 + 0.5 * np.sin(0.2)) / 2.0 * h
        assert abs(pts[1][1] - expect) <= 1
    # an infinite value is not off scale but no value: it breaks the line, as NaN does
    fig = Figure(6, 4)
    (ax,) = fig.grid(1, 1)
    ax.line(np.arange(5.0), [0.0, 1.0, np.inf, 2.0, 3.0], "#000000")
    root = ElementTree.fromstring(to_svg(fig))
    [d] = [e.get("d") for e in root.iter("{http://www.w3.org/2000/svg}path") if "l" in e.get("d")]
    assert d.count("M") == 2


def test_tick_labels_differ_for_narrow_ranges_and_overflow_has_none():
    from homeokinesis.analysis.figure import nice_ticks

    for lo, hi in ((0.499999, 0.500001), (1999900, 2000100), (1e-5, 1.0001e-5)):
        labels = [s for _, s in nice_ticks(lo, hi, 4)]
        assert len(labels) >= 2 and len(set(labels)) == len(labels), (lo, hi, labels)
    assert nice_ticks(-1.7e308, 1.7e308, 4) == []


def test_text_with_control_characters_and_markup_stays_well_formed():
    from homeokinesis.analysis.figure import Figure
    from homeokinesis.analysis.figure.svg import svg_size, to_svg

    fig = Figure(6, 4, title='bad \x01 <&> "name"')
    (ax,) = fig.grid(1, 1)
    ax.line([0, 1], [0, 1], "#000000", label="a\x1fb <c>")
    root = ElementTree.fromstring(to_svg(fig))
    texts = ["".join(e.itertext()) for e in root.iter("{http://www.w3.org/2000/svg}text")]
    assert 'bad ? <&> "name"' in texts and "a?b <c>" in texts
    # an SVG of another writer: a prolog before the element, sizes in pt
    other = (
        '<?xml version="1.0"?>\n<svg xmlns="http://www.w3.org/2000/svg" width="72pt" height="36pt">'
    )
    assert svg_size(other) == (100, 50) and svg_size("not a figure") is None


def test_a_long_legend_below_keeps_its_last_channel_and_the_onset():
    from homeokinesis.analysis.plots import _figure6

    n = 20
    ps = np.arange(0, 6000, 10)
    C = np.zeros((len(ps), n, n))
    A = np.zeros((len(ps), n, n))
    names = [f"s{i}" for i in range(n)]
    fig = _figure6("b0", ps, C, A, 500, names, names)
    labels = [e.label for e in fig.axes[0].legend]
    assert labels == ["A₀,₀", "... 18 more (blue to red) ...", "A₁₉,₀", "onset (step 500)"]


def test_the_sensors_and_motors_figure_is_as_wide_as_its_legends_need():
    from homeokinesis.analysis.figure import legend_columns
    from homeokinesis.analysis.plots import _sensors_motors

    n = 80
    steps = np.arange(2000)
    x = np.zeros((len(steps), n))
    names = [f"muscle_<&>_{i}_with_a_long_name" for i in range(n)]
    fig = _sensors_motors("b0", steps, x, x, names, names, None)
    W = fig.width * 100
    ax = fig.axes[0]
    _, widths = legend_columns(ax, W)
    assert len(widths) == 7 and ax.box[2] * W + 0.01 * (ax.box[2] - ax.box[0]) * W + sum(widths) < W


def test_only_the_matplotlib_renderer_imports_matplotlib_and_a_run_never_does(tmp_path):
    """Figures are drawn by our SVG writer; Matplotlib only draws PNG/PDF on demand."""
    import ast
    import subprocess
    import sys

    import homeokinesis

    src = Path(homeokinesis.__file__).resolve().parent
    importers = set()
    for path in src.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom)
                else []
            )
            if any(n.split(".")[0] == "matplotlib" for n in names):
                importers.add(path.relative_to(src).as_posix())
    assert importers == {"analysis/figure/mpl.py"}
    args = ["run", "snake", "--steps", "300", "--quiet", "--out", str(tmp_path / "r")]
    code = (
        "import sys; from homeokinesis.cli import main; "
        f"assert main({args!r}) == 0; print('matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False"
    assert (tmp_path / "r" / "plots" / "sensors_motors.svg").is_file()
