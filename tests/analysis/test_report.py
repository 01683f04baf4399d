"""report.html of a run and of a sweep: content, definitions, links, speed, and a real browser.

The run is a real one (``homeokinesis run snake --steps 3000`` plus a 2 s video, made once
per session); the browser tests open the pages in headless Chromium (Debian's
``chromium`` package, which .ci/run installs) and read, over the DevTools protocol, whether
every image decoded, whether the video loaded its metadata, and what went to the console.
"""

from __future__ import annotations

import ast
import base64
import contextlib
import fnmatch
import html
import importlib
import inspect
import json
import os
import pkgutil
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path
from xml.etree import ElementTree

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import tomli_w

from homeokinesis.analysis import metric_docs, metrics, stamper
from homeokinesis.analysis.metric_docs import DEFINITIONS, definition
from homeokinesis.analysis.metrics import write_metrics
from homeokinesis.analysis.plots import make_plots
from homeokinesis.analysis.report import (
    FIGURE_CAPTIONS,
    NO_DEFINITION,
    fmt,
    image_size,
    metric_sections,
    undefined_metrics,
    write_report,
    write_sweep_report,
)
from tests.analysis.figures import content_problem

#: Tests on the real run are marked slow: its fixture runs and renders it once, about 30 s.
REAL_STEPS = 3000
#: write_report must take well under this, s, for a run with about 10 figures.
REPORT_SECONDS = 0.5


# --- a real run ------------------------------------------------------------------------


def _cli() -> list[str]:
    exe = Path(sys.executable).parent / "homeokinesis"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "homeokinesis.cli"]


def _run_cli(*args: str) -> None:
    done = subprocess.run([*_cli(), *args], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"homeokinesis {' '.join(args)} failed:\n{done.stderr[-3000:]}"


@pytest.fixture(scope="session")
def real_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real snake run of 3000 steps with its metrics, plots and a 2 s video."""
    out = tmp_path_factory.mktemp("report") / "snake"
    _run_cli("run", "snake", "--steps", str(REAL_STEPS), "--out", str(out), "--quiet")
    _run_cli("video", str(out), "--seconds", "2", "--speed", "1")  # a 2 s video
    assert (out / "video.mp4").is_file()
    return out


@pytest.fixture(scope="session")
def real_report(real_run: Path) -> tuple[Path, str]:
    path = write_report(real_run)
    return path, path.read_text(encoding="utf-8")


# --- reading the page back -------------------------------------------------------------


class _Page(HTMLParser):
    """Tables (rows of cell texts), <img>, <video> and <a> attributes of a page."""

    def __init__(self, text: str):
        super().__init__()
        self.tables: list[list[list[str]]] = []
        self.images: list[dict] = []
        self.videos: list[dict] = []
        self.links: list[str] = []
        self.classes: list[tuple[str, str]] = []  # (class of a cell, its text)
        self.title = ""
        # a table inside a cell (a list metric's) is a table of its own, and its text is
        # also the outer cell's, its cells separated by spaces
        self._open: list[list[list[str]]] = []  # the tables being read, innermost last
        self._cells: list[list[str]] = []  # the text of each open cell, innermost last
        self._cell_classes: list[str] = []
        self._in_title = False
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self.tables.append([])
            self._open.append(self.tables[-1])
        elif tag == "tr":
            self._open[-1].append([])
        elif tag in ("td", "th"):
            self._cells.append([])
            self._cell_classes.append(a.get("class") or "")
        elif tag == "img":
            self.images.append(a)
        elif tag == "video":
            self.videos.append(a)
        elif tag == "a" and "href" in a:
            self.links.append(a["href"])
        elif tag == "title":
            self._in_title = True

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cells:
            text = "".join(self._cells.pop()).strip()
            cls = self._cell_classes.pop()
            self._open[-1][-1].append(text)
            if cls:
                self.classes.append((cls, text))
            if self._cells:
                self._cells[-1].append(" ")
        elif tag == "table" and self._open:
            self._open.pop()
        elif tag == "title":
            self._in_title = False

    def handle_data(self, data):
        for cell in self._cells:
            cell.append(data)
        if self._in_title:
            self.title += data

    def table(self, first_header: str) -> list[list[str]]:
        """The first table whose first header cell is ``first_header`` (header row included)."""
        for t in self.tables:
            if t and t[0] and t[0][0] == first_header:
                return t
        raise AssertionError(f"no table headed {first_header!r}")


def _metric_rows(page: _Page) -> dict[str, list[str]]:
    table = page.table("metric")
    return {row[0]: row for row in table[1:]}


# --- the run page ----------------------------------------------------------------------


@pytest.mark.slow
def test_title_settings_and_provenance(real_run, real_report):
    _, text = real_report
    page = _Page(text)
    meta = json.loads((real_run / "meta.json").read_text())
    assert page.title == "snake · seed 0 · snake0 (snake) · rule homeokinetic"
    settings = {row[0]: row[1] for row in page.table("setting")[1:]}
    assert settings["steps"] == str(REAL_STEPS)
    assert settings["seed"] == "0"
    assert settings["control_interval"] == "0.01"
    items = {row[0]: row[1] for row in page.table("item")[1:]}
    assert items["git_revision"] == meta["git_revision"]
    assert items["mujoco"] == meta["mujoco"]
    assert items["started"] == meta["started"]
    assert f"run snake --steps {REAL_STEPS}" in items["command"]
    assert "eps_c" in text and "max_speed" in text  # controller and body settings
    assert "No scripted events." in text


@pytest.mark.slow
def test_every_metric_is_shown_with_its_value_and_definition(real_run, real_report):
    _, text = real_report
    rows = _metric_rows(_Page(text))
    agent = json.loads((real_run / "metrics.json").read_text())["agents"]["snake0"]
    names = dict(metric_sections({"agents": {"snake0": agent}})["agents"]["snake0"])
    assert len(names) >= 30
    meta = json.loads((real_run / "meta.json").read_text())["agents"][0]
    lists = 0
    for name, value in names.items():
        assert name in rows, f"metric {name} is not in the table"
        _, shown, doc = rows[name]
        if isinstance(value, list) and value:  # a small table: its header, then its rows
            lists += 1
            if isinstance(value[0], dict):
                keys = list(value[0])
                cells = keys + [fmt(r[k]) for r in value for k in keys]
            else:
                head = meta["channel_names"] if len(value) == meta["n_motors"] else None
                cells = (head or [str(i) for i in range(len(value))]) + [fmt(v) for v in value]
            assert shown.split() == cells, name
        else:
            assert shown == fmt(value), name
        assert doc == definition(name) != NO_DEFINITION, name
    assert lists >= 2  # saturation_fraction by motor, center_area_growth by step


@pytest.mark.slow
def test_figures_are_embedded_and_decode(real_run, real_report):

    page = _Page(real_report[1])
    order = list(FIGURE_CAPTIONS)
    plots = sorted((real_run / "plots").glob("*.svg"), key=lambda p: order.index(p.stem))
    assert len(plots) >= 4
    # the run's own figures, in the order of their captions, each with its caption
    assert [p.stem for p in plots] == [n for n in order if (real_run / f"plots/{n}.svg").exists()]
    for p in plots:
        assert FIGURE_CAPTIONS[p.stem] in html.unescape(real_report[1])
    assert [img["alt"] for img in page.images] == [p.name for p in plots]
    for img, path in zip(page.images, plots):
        head = "data:image/svg+xml;base64,"
        assert img["src"].startswith(head)
        data = base64.b64decode(img["src"][len(head) :], validate=True)
        assert data == path.read_bytes()
        root = ElementTree.fromstring(data)
        size = (int(root.get("width")), int(root.get("height")))
        assert size == image_size(data) == (int(img["width"]), int(img["height"]))


def test_a_png_drawn_on_demand_is_shown_only_where_no_svg_is(tmp_path):
    from PIL import Image

    run = tmp_path / "run"
    (run / "plots").mkdir(parents=True)
    (run / "config.toml").write_text(tomli_w.dumps({"scenario": "x", "seed": 0, "steps": 5}))
    (run / "plots" / "figure6.svg").write_text(
        '<svg xmlns="http://www.w3.org/2000/svg" width="30" height="20"></svg>'
    )
    for name in ("figure6", "old"):  # one beside its SVG, one from an older run
        Image.new("RGB", (40, 10), "white").save(run / "plots" / f"{name}.png")
    (run / "plots" / "broken.svg").write_text("not a figure")
    page = _Page(write_report(run).read_text())
    assert [i["alt"] for i in page.images] == ["figure6.svg", "old.png"]
    assert [(i["width"], i["height"]) for i in page.images] == [("30", "20"), ("40", "10")]
    assert "plots/broken.svg</a> is not a figure (PNG or SVG)" in (run / "report.html").read_text()


@pytest.mark.slow
def test_every_figure_of_a_real_run_shows_something(real_run):
    # as Matplotlib draws the figures' descriptions (Chromium checks the SVGs themselves)
    plots = make_plots(real_run, "png")
    assert len(plots) >= 5
    assert [problem for p in plots if (problem := content_problem(p))] == []


@pytest.mark.slow
def test_links_and_video_point_at_files_on_disk(real_run, real_report):
    page = _Page(real_report[1])
    targets = {h for h in page.links if not h.startswith("#")}
    for href in targets:
        assert "://" not in href and not href.startswith("/"), f"{href} is not relative"
        assert (real_run / href).exists(), f"link {href} points at nothing"
    chunks = {p.relative_to(real_run).as_posix() for p in (real_run / "timeseries").iterdir()}
    assert chunks and chunks <= targets
    assert {"config.toml", "meta.json", "metrics.json"} <= targets
    assert [v["src"] for v in page.videos] == ["video.mp4"]


@pytest.mark.slow
def test_report_is_fast(real_run, tmp_path):
    """About 10 figures: the run's, each copied once more."""
    run = tmp_path / "run"
    shutil.copytree(real_run, run, ignore=shutil.ignore_patterns("checkpoints"))
    for p in sorted((run / "plots").glob("*.svg")):
        shutil.copy(p, p.with_name(f"copy-{p.name}"))
    n = len(list((run / "plots").glob("*.svg")))
    assert n >= 8
    write_report(run)  # warm the file cache
    t0 = time.perf_counter()
    write_report(run)
    elapsed = time.perf_counter() - t0
    print(f"write_report with {n} figures: {elapsed * 1e3:.1f} ms")
    assert elapsed < REPORT_SECONDS


def test_text_is_escaped_and_missing_definitions_are_shown(tmp_path):
    run = tmp_path / "odd"
    run.mkdir()
    evil = "<script>alert(1)</script>"
    (run / "config.toml").write_text(tomli_w.dumps({"scenario": evil, "seed": 3, "steps": 5}))
    (run / "meta.json").write_text(json.dumps({"command": ["run", evil], "agents": []}))
    metrics_json = {"agents": {"a&b": {"jump_count": 2, "mystery<b>": 1.5}}}
    (run / "metrics.json").write_text(json.dumps(metrics_json))
    text = write_report(run).read_text()
    assert "<script>" not in text and "<b>" not in text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    page = _Page(text)
    rows = _metric_rows(page)
    assert rows["mystery<b>"][2] == NO_DEFINITION
    assert rows["jump_count"][2] == definition("jump_count")
    assert undefined_metrics(metrics_json) == ["mystery<b>"]
    assert "No figures in plots/: <code>homeokinesis plot" in text and not page.videos


def test_settings_show_the_body_and_list_metrics_are_small_tables(tmp_path):
    run = tmp_path / "dep"
    run.mkdir()
    config = {
        "scenario": "snake",
        "seed": 1,
        "body": {"robot": "snake", "sensors": "angle", "servo": "position", "kp": 1000.0},
        "controller": {"rule": "dep"},
    }
    (run / "config.toml").write_text(tomli_w.dumps(config))
    agent = {"prefix": "snake0", "robot": "snake", "n_sensors": 2, "n_motors": 2}
    agent |= {"channel_names": ["j0", "j1"], "sensor_names": ["s0", "s1"]}
    (run / "meta.json").write_text(json.dumps({"agents": [agent]}))
    growth = [{"step": 10000, "area": 72.9}, {"step": 20000, "area": 151.6}]
    m = {"saturation_fraction": [0.25, 0.5], "center_area_growth": growth}
    metrics_json = {"agents": {"snake0": {**m, "mujoco_resets": 2, "hints": ["kp is high"]}}}
    (run / "metrics.json").write_text(json.dumps(metrics_json))
    text = write_report(run).read_text()
    page = _Page(text)
    settings = {
        row[0]: row[1] for t in page.tables if t[0][:2] == ["setting", "value"] for row in t[1:]
    }
    assert settings["robot"] == "snake"
    assert settings["sensors"] == "angle" and settings["servo"] == "position"
    assert "<h3>Body (snake)</h3>" in text
    rows = _metric_rows(page)
    assert rows["saturation_fraction"][1].split() == ["j0", "j1", "0.25", "0.5"]
    assert rows["center_area_growth"][1].split() == [
        "step",
        "area",
        "10000",
        "72.9",
        "20000",
        "151.6",
    ]
    assert ("num alarm", "2") in page.classes  # mujoco_resets > 0 in red
    assert '<p class="alarm"><code>mujoco_resets</code> = 2' in text
    assert '<p class="alarm">kp is high</p>' in text
    assert "hints" not in rows
    # none in red where all is well
    metrics_json["agents"]["snake0"] |= {"mujoco_resets": 0, "hints": []}
    (run / "metrics.json").write_text(json.dumps(metrics_json))
    assert "alarm" not in "".join(c for c, _ in _Page(write_report(run).read_text()).classes)
    # an older config: the robot at the top level, its settings in a table of its name
    old = {"scenario": "snake", "robot": "snake", "snake": {"kp": 5.0}}
    (run / "config.toml").write_text(tomli_w.dumps(old))
    text = write_report(run).read_text()
    assert "<h3>Body (snake)</h3>" in text and "<td>kp</td><td>5.0</td>" in text


def test_a_run_without_metrics_still_gets_a_page(tmp_path):
    run = tmp_path / "killed"
    run.mkdir()
    (run / "config.toml").write_text(tomli_w.dumps({"scenario": "snake", "seed": 0}))
    assert "metrics.json not found" in write_report(run).read_text()


def test_several_agents_get_a_column_each_and_entanglement_a_table(multi_run):
    write_metrics(multi_run)
    page = _Page(write_report(multi_run).read_text())
    table = page.table("metric")
    assert table[0] == ["metric", "snake0", "snake1", "blob0", "definition"]
    assert "entanglement.snake0-snake1" not in undefined_metrics(
        json.loads((multi_run / "metrics.json").read_text())
    )
    pair = [t for t in page.tables if t[0][:2] == ["metric", "snake0-snake1"]]
    assert pair and {r[0] for r in pair[0][1:]} >= {"episodes", "contact_fraction"}


# --- no metric without a definition ----------------------------------------------------


def _written_keys(module) -> tuple[set[str], set[str]]:
    """Names the analysis writes into an agent's ``res`` dict: literal ones and f-string
    patterns (``calm_steps_after_*``), read from the module's source."""
    names, patterns = set(), set()

    def key(node: ast.AST) -> None:
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            names.add(node.value)
        elif isinstance(node, ast.JoinedStr):
            patterns.add(
                "".join(v.value if isinstance(v, ast.Constant) else "*" for v in node.values)
            )

    for node in ast.walk(ast.parse(inspect.getsource(module))):
        targets = []
        if isinstance(node, ast.Assign):
            targets, value = node.targets, node.value
        elif isinstance(node, ast.AnnAssign):
            targets, value = [node.target], node.value
        for t in targets:
            if (
                isinstance(t, ast.Subscript)
                and isinstance(t.value, ast.Name)
                and t.value.id == "res"
            ):
                key(t.slice)
            if isinstance(t, ast.Name) and t.id == "res" and isinstance(value, ast.Dict):
                for k in value.keys:
                    key(k)
    return names, patterns


def _documented(name: str) -> bool:
    """A definition for the name itself or for its dotted parts."""
    return definition(name) is not None or any(k.startswith(f"{name}.") for k in DEFINITIONS)


@pytest.mark.slow
def test_every_metric_the_analysis_writes_has_a_definition(
    real_run, snake_run, multi_run, model_run
):
    missing = set()
    for run in (snake_run, multi_run, model_run):
        missing |= set(undefined_metrics(write_metrics(run)))
    missing |= set(undefined_metrics(json.loads((real_run / "metrics.json").read_text())))
    # the metrics package's parts, each read from its own source
    parts = [
        importlib.import_module(f"{metrics.__name__}.{m.name}")
        for m in pkgutil.iter_modules(metrics.__path__)
    ]
    for module in (*parts, stamper):
        names, patterns = _written_keys(module)
        missing |= {n for n in names if not _documented(n)}
        missing |= {p for p in patterns if not fnmatch.filter(DEFINITIONS, p)}
    thresholds = {**metrics.THRESHOLDS, **metrics.MODEL_THRESHOLDS, **stamper.STAMPER_THRESHOLDS}
    missing |= {f"thresholds.{k}" for k in thresholds if definition(f"thresholds.{k}") is None}
    assert not missing, (
        f"metrics without a definition in analysis/metric_docs.py: {', '.join(sorted(missing))}"
    )


def test_key_metrics_are_defined():
    from homeokinesis.worlds.registry import robots

    keys = [metric_docs.key_metrics(name) for name in robots()]
    for names in (*keys, metric_docs.GENERIC_KEY_METRICS):
        assert [n for n in names if definition(n) is None] == []


# --- the sweep page --------------------------------------------------------------------


def _sweep(tmp_path: Path, real_run: Path, variants: list[dict]) -> Path:
    """A sweep folder of copies of the real run, each with its seed and settings changed
    and its metrics shifted by its index (plots and logs left out)."""
    sweep = tmp_path / "sweep"
    config = tomllib.loads((real_run / "config.toml").read_text())
    base = json.loads((real_run / "metrics.json").read_text())
    for i, v in enumerate(variants):
        run = sweep / v.get("name", f"seed{v['seed']}")
        run.mkdir(parents=True)
        cfg = json.loads(json.dumps(config))
        cfg["seed"] = v["seed"]
        cfg["controller"]["eps_c"] = v.get("eps_c", cfg["controller"]["eps_c"])
        (run / "config.toml").write_text(tomli_w.dumps(cfg))
        shutil.copy(real_run / "meta.json", run / "meta.json")
        m = json.loads(json.dumps(base))
        m["agents"]["snake0"]["jump_count"] = i
        m["agents"]["snake0"]["center_area_covered"] = 10.0 + i
        (run / "metrics.json").write_text(json.dumps(m))
    return sweep


def _decoded(img: dict) -> tuple[int, int]:
    data = base64.b64decode(img["src"].split(",", 1)[1], validate=True)
    size = image_size(data)
    assert size is not None and size[0] > 100
    return size


@pytest.mark.slow
def test_sweep_page_has_a_row_per_run_and_a_figure_per_varying_setting(tmp_path, real_run):
    variants = [
        {"seed": s, "eps_c": e, "name": f"eps{k}-seed{s}"}
        for k, e in enumerate((0.05, 0.1))
        for s in (0, 1)
    ]
    sweep = _sweep(tmp_path, real_run, variants)
    pq.write_table(pa.table({"seed": [0, 1]}), sweep / "sweep.parquet")
    path = write_sweep_report(sweep)
    page = _Page(path.read_text())
    table = page.table("run")
    head = table[0]
    assert head[:3] == ["run", "seed", "controller.eps_c"]
    assert "jump_count" in head and "center_path_length" in head  # the snake's summary
    runs = table[1:]  # no mean over runs of different settings
    assert [r[0] for r in runs] == ["eps0-seed0", "eps0-seed1", "eps1-seed0", "eps1-seed1"]
    assert [r[2] for r in runs] == ["0.05", "0.05", "0.1", "0.1"]
    assert [r[head.index("jump_count")] for r in runs] == ["0", "1", "2", "3"]
    # a row per grid point: the mean ± sd over its seeds, never over both values
    grid = page.table("controller.eps_c")
    assert grid[0][:2] == ["controller.eps_c", "runs"]
    jumps = grid[0].index("jump_count")
    assert [(r[0], r[1], r[jumps]) for r in grid[1:]] == [
        ("0.05", "2", "0.5 ± 0.7071"),
        ("0.1", "2", "2.5 ± 0.7071"),
    ]
    for r in sorted(sweep.glob("*/report.html")):
        assert f"{r.parent.name}/report.html" in page.links
    assert len(list(sweep.glob("*/report.html"))) == 4
    assert "sweep.parquet" in page.links
    # eps_c varies (seed too, but as the replicate): one figure, against eps_c
    assert [img["alt"] for img in page.images] == ["metrics against controller.eps_c"]
    _decoded(page.images[0])


@pytest.mark.slow
def test_sweep_over_seeds_only_plots_against_the_seed(tmp_path, real_run):
    sweep = _sweep(tmp_path, real_run, [{"seed": s} for s in (10, 2, 0, 1)])
    page = _Page(write_sweep_report(sweep, run_reports=False).read_text())
    table = page.table("run")
    assert table[0][2] != "controller.eps_c"
    assert [r[0] for r in table[1:-2]] == ["seed0", "seed1", "seed2", "seed10"]  # natural order
    assert [img["alt"] for img in page.images] == ["metrics against seed"]
    _decoded(page.images[0])
    assert not list(sweep.glob("*/report.html"))


# --- a real browser --------------------------------------------------------------------


@pytest.fixture(scope="session")
def chromium() -> str:
    """The browser's executable; a test asking for it first skips before the real run."""
    pytest.importorskip("websockets", reason="the DevTools client needs `websockets`")
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        if exe := shutil.which(name):
            return exe
    pytest.skip(
        "no chromium on PATH (.ci/run installs Debian's chromium package with apt-get; "
        "install it with `apt-get install -y chromium`)"
    )


class _DevTools:
    """A DevTools protocol connection: commands wait for their reply, events are kept."""

    def __init__(self, ws):
        self.ws = ws
        self.events: list[dict] = []
        self._id = 0

    def call(self, method: str, params: dict | None = None, session: str | None = None):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        self.ws.send(json.dumps(msg))
        while True:
            reply = json.loads(self.ws.recv(timeout=60))
            if reply.get("id") != self._id:
                self.events.append(reply)
                continue
            if "error" in reply:
                raise AssertionError(f"DevTools {method}: {reply['error']}")
            return reply["result"]

    def wait_for(self, method: str, timeout: float = 60) -> None:
        deadline = time.monotonic() + timeout
        while not any(e.get("method") == method for e in self.events):
            left = max(0.1, deadline - time.monotonic())
            self.events.append(json.loads(self.ws.recv(timeout=left)))


@contextlib.contextmanager
def _headless_chromium(exe: str) -> Iterator[_DevTools]:
    """Start headless Chromium with a fresh profile; yield its browser DevTools connection."""
    from websockets.sync.client import connect

    # a helper of Chromium that outlives even the end of its group (one that left it)
    # must not fail the test by writing into the profile while it is removed
    with tempfile.TemporaryDirectory(ignore_cleanup_errors=True) as profile:
        flags = ["--headless=new", "--disable-gpu", "--no-sandbox", "--no-first-run"]
        flags += ["--no-default-browser-check", "--disable-extensions", "--mute-audio"]
        flags += [f"--user-data-dir={profile}", "--remote-debugging-port=0", "about:blank"]
        proc = subprocess.Popen(
            [exe, *flags],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # its own process group, with its helpers
        )
        try:
            port_file = Path(profile) / "DevToolsActivePort"  # the port, then the path
            deadline = time.monotonic() + 60
            while not (port_file.is_file() and len(port_file.read_text().split()) == 2):
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise AssertionError(f"{exe} did not open its DevTools port within 60 s")
                time.sleep(0.05)
            port, path = port_file.read_text().split()
            url = f"ws://127.0.0.1:{port}{path}"
            with connect(url, max_size=None, open_timeout=30) as ws:
                yield _DevTools(ws)
        finally:
            _end_group(proc)


def _end_group(proc: subprocess.Popen) -> None:
    """End Chromium and its helpers (renderers, crashpad), which outlive a terminated
    main process and may go on writing into the profile: SIGTERM to the process group,
    SIGKILL after 10 s, until none of the group is left."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        deadline = time.monotonic() + 10
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        while time.monotonic() < deadline:
            proc.poll()  # reaps the main process; its helpers are reaped by init
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.05)


#: Evaluated in the page once it has loaded: waits for the video's metadata (or its error)
#: and the images' decoding, then reports both.
_PROBE = """(async () => {
  const videos = [...document.querySelectorAll('video')];
  await Promise.all(videos.map(v => v.readyState >= 1 || v.error ? null : new Promise(r => {
    v.addEventListener('loadedmetadata', r, {once: true});
    v.addEventListener('error', r, {once: true});
    setTimeout(r, 20000);
  })));
  await Promise.all([...document.images].map(i => i.decode().catch(() => null)));
  return {
    images: [...document.images].map(i => {
      // the image as the browser draws it, at its own size, as a PNG data URL
      let pixels = null;
      if (i.naturalWidth) {
        const c = document.createElement('canvas');
        c.width = i.naturalWidth;
        c.height = i.naturalHeight;
        c.getContext('2d').drawImage(i, 0, 0);
        pixels = c.toDataURL('image/png');
      }
      return {alt: i.alt, complete: i.complete, width: i.naturalWidth,
              height: i.naturalHeight, pixels: pixels};
    }),
    videos: videos.map(v => ({src: v.currentSrc, readyState: v.readyState,
                              error: v.error ? v.error.code + ' ' + v.error.message : null,
                              width: v.videoWidth, duration: v.duration})),
  };
})()"""


def _errors(events: list[dict]) -> list[str]:
    """Console errors, uncaught exceptions, error log entries and failed loads."""
    out = []
    for e in events:
        m, p = e.get("method"), e.get("params", {})
        if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append(f"console.{p['type']}: {[a.get('value') for a in p.get('args', [])]}")
        elif m == "Runtime.exceptionThrown":
            out.append(f"exception: {p.get('exceptionDetails', {}).get('text')}")
        elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            out.append(f"log: {p['entry'].get('text')} {p['entry'].get('url', '')}")
        elif m == "Network.loadingFailed" and not p.get("canceled"):
            out.append(f"load failed: {p.get('errorText')}")
    return out


def _open_in_chromium(exe: str, page: Path) -> tuple[dict, list[str]]:
    """What the page showed (images, videos) and the errors it caused, in Chromium."""
    with _headless_chromium(exe) as browser:
        target = browser.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        attached = browser.call("Target.attachToTarget", {"targetId": target, "flatten": True})
        session = attached["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            browser.call(f"{domain}.enable", session=session)
        browser.call("Page.navigate", {"url": page.resolve().as_uri()}, session=session)
        browser.wait_for("Page.loadEventFired")
        result = browser.call(
            "Runtime.evaluate",
            {"expression": _PROBE, "awaitPromise": True, "returnByValue": True},
            session=session,
        )
        assert "exceptionDetails" not in result, result
        seen = result["result"]["value"]
        for img in seen["images"]:
            if img.get("pixels"):
                img["pixels"] = base64.b64decode(img["pixels"].split(",", 1)[1])
        return seen, _errors(browser.events)


@pytest.mark.slow
@pytest.mark.skipif(os.name != "posix", reason="headless Chromium is driven on POSIX only")
def test_run_page_loads_its_figures_and_video_in_chromium(chromium, real_run, real_report):
    path, text = real_report
    seen, errors = _open_in_chromium(chromium, path)
    assert errors == []
    n = len(_Page(text).images)
    assert n >= 4 and len(seen["images"]) == n
    for img in seen["images"]:
        assert img["complete"] and img["width"] > 0 and img["height"] > 0, img["alt"]
    # every figure, as Chromium drew its SVG, shows lines: not blank, not a band
    problems = [content_problem(img["pixels"], img["alt"]) for img in seen["images"]]
    assert [p for p in problems if p] == []
    [video] = seen["videos"]
    assert video["error"] is None and video["readyState"] >= 1, video
    assert video["src"].endswith("/video.mp4") and video["width"] > 0
    assert 1.5 < video["duration"] < 2.5


@pytest.mark.slow
@pytest.mark.skipif(os.name != "posix", reason="headless Chromium is driven on POSIX only")
def test_sweep_page_loads_its_figures_in_chromium(chromium, tmp_path, real_run):
    sweep = _sweep(tmp_path, real_run, [{"seed": s, "eps_c": 0.05 * s + 0.05} for s in (0, 1)])
    seen, errors = _open_in_chromium(chromium, write_sweep_report(sweep))
    assert errors == []
    assert seen["images"] and all(i["width"] > 0 for i in seen["images"])


@pytest.mark.slow
@pytest.mark.skipif(os.name != "posix", reason="headless Chromium is driven on POSIX only")
def test_the_browser_check_sees_a_broken_video_and_a_missing_file(chromium, tmp_path, real_run):
    run = tmp_path / "broken"
    shutil.copytree(real_run, run, ignore=shutil.ignore_patterns("checkpoints", "timeseries"))
    (run / "video.mp4").write_bytes(b"not a video")
    path = write_report(run)
    path.write_text(path.read_text().replace("</body>", '<img src="gone.png" alt="gone"></body>'))
    seen, errors = _open_in_chromium(chromium, path)
    [video] = seen["videos"]
    assert video["error"] is not None and video["readyState"] == 0
    assert [i["width"] for i in seen["images"] if i["alt"] == "gone"] == [0]
    assert any("gone.png" in e or "ERR_FILE_NOT_FOUND" in e for e in errors), errors
