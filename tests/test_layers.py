"""The package's layers (docs/architecture.md): no import goes up a layer, none closes a circle.

Every ``import`` and ``from ... import`` of every module is read with ``ast``, those inside
functions and under ``TYPE_CHECKING`` included. A module left at an old path
(:mod:`homeokinesis._moved`) is the module it names and is read as that module.
"""

from __future__ import annotations

import ast
import importlib
import sys
import warnings
from pathlib import Path

import pytest

import homeokinesis

SRC = Path(homeokinesis.__file__).resolve().parent
#: bottom to top; a module may import its own layer's and the layers below. The package's
#: root (its public names) and the CLI are the top.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("errors", "config", "_version", "_moved"),
    ("storage",),
    ("controllers", "wiring"),
    ("worlds",),
    ("run",),
    ("robots", "analysis", "envs"),
    ("watch", "sweeps"),
    ("rl",),
    ("cli", "", "experiment"),  # experiment: old paths only (each module moved)
)


def _modules() -> dict[str, Path]:
    out = {}
    for path in SRC.rglob("*.py"):
        parts = ("homeokinesis", *path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _moved_to(tree: ast.Module) -> str | None:
    """The new module of a module left at its old path, else None."""
    for node in tree.body:
        if (
            isinstance(node, ast.Expr)
            and isinstance(node.value, ast.Call)
            and getattr(node.value.func, "id", None) == "alias"
        ):
            return node.value.args[1].value
    return None


def _imports(name: str, tree: ast.Module) -> set[str]:
    """The package's modules that ``name`` imports, anywhere in its code."""
    package = name if MODULES[name].name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, *([base] if base else [])])
            # ``from PACKAGE import module`` depends on that module, not on the package's
            # __init__ (which Python runs first, but which is not what the code uses)
            subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES]
            names = [a for a in node.names if f"{base}.{a.name}" not in MODULES]
            targets = subs + ([base] if names else [])
        else:
            continue
        for t in targets:
            while t and t not in MODULES and "." in t:
                t = t.rpartition(".")[0]
            if t in MODULES and t != name:
                found.add(t)
    return found


def _graph() -> tuple[dict[str, set[str]], dict[str, str]]:
    trees = {m: ast.parse(p.read_text(), str(p)) for m, p in MODULES.items()}
    moved = {m: new for m, t in trees.items() if (new := _moved_to(t)) is not None}
    edges = {}
    for m, t in trees.items():
        if m in moved:
            continue
        edges[m] = {moved.get(d, d) for d in _imports(m, t)} - {m}
    return edges, moved


EDGES, MOVED = _graph()


def layer(module: str) -> int:
    """The layer of ``module`` (a KeyError names a package missing from LAYERS)."""
    rest = module.removeprefix("homeokinesis").removeprefix(".")
    top = rest.split(".")[0]
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    raise KeyError(f"{module}: its package {top!r} has no layer in LAYERS")


def test_every_package_has_a_layer() -> None:
    for m in EDGES:
        layer(m)


def test_no_import_goes_up_a_layer() -> None:
    up = sorted(
        f"{m} (layer {layer(m)}) imports {d} (layer {layer(d)})"
        for m, deps in EDGES.items()
        for d in deps
        if layer(d) > layer(m)
    )
    assert not up, "\n".join(up)


def _cycle() -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in sorted(EDGES.get(m, ())):
            if state.get(d) == 1:
                return [*stack[stack.index(d) :], d]
            if d not in state and (found := visit(d)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(EDGES):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_no_import_closes_a_circle() -> None:
    cycle = _cycle()
    assert cycle is None, " -> ".join(cycle or [])


def test_moved_modules_only_alias() -> None:
    """A module at an old path holds its docstring and the alias, nothing else, and names
    a module that exists."""
    for old, new in MOVED.items():
        tree = ast.parse(MODULES[old].read_text())
        kinds = [type(n).__name__ for n in tree.body]
        assert kinds == ["Expr", "ImportFrom", "Expr"], (old, kinds)
        assert new in MODULES and new not in MOVED, (old, new)


def test_the_check_sees_an_upward_and_a_circular_import() -> None:
    """The checks above can fail: a made-up module of the storage layer importing the run,
    and two modules importing each other, are found."""
    fake = "homeokinesis.storage.fake"
    tree = ast.parse("def f():\n    from homeokinesis.run import rundir\n")
    MODULES[fake] = SRC / "storage" / "fake.py"
    try:
        deps = _imports(fake, tree)
    finally:
        del MODULES[fake]
    assert "homeokinesis.run.rundir" in deps
    assert layer("homeokinesis.run.rundir") > layer(fake)
    added = [
        (a, b)
        for a, b in (
            ("homeokinesis.errors", "homeokinesis.config"),
            ("homeokinesis.config", "homeokinesis.errors"),
        )
        if b not in EDGES[a]
    ]
    for a, b in added:
        EDGES[a].add(b)
    try:
        assert _cycle() is not None
    finally:
        for a, b in added:
            EDGES[a].discard(b)


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_paths_are_the_new_modules(old: str) -> None:
    """``import OLD`` gives the new module (or one that forwards to it and to the few
    names that moved elsewhere), with a DeprecationWarning pointing at the import."""
    sys.modules.pop(old, None)  # imported before by another test: import it afresh
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        module = importlib.import_module(old)
    new = importlib.import_module(MOVED[old])
    assert module is new or module._new is new
    for name in getattr(module, "_extras", {}):
        assert getattr(module, name) is not None, (old, name)
    said = [w for w in seen if w.category is DeprecationWarning]
    assert [str(w.message) for w in said] == [
        f"{old} has moved to {MOVED[old]}; the old path goes in 0.3"
    ]
    assert said[0].filename == __file__  # the importing line, where default filters show it


def test_nothing_of_ours_imports_an_old_path() -> None:
    """Old paths are for users' code: the package's own modules import the new ones."""
    trees = {m: ast.parse(p.read_text()) for m, p in MODULES.items() if m not in MOVED}
    used = sorted(
        f"{m} imports {d}" for m, t in trees.items() for d in _imports(m, t) if d in MOVED
    )
    assert not used, "\n".join(used)


def test_the_registry_skips_exactly_the_old_paths_among_the_robots() -> None:
    import homeokinesis.robots as robots

    here = {m.rpartition(".")[2] for m in MOVED if m.startswith("homeokinesis.robots.")}
    assert set(robots.MOVED) == here


def test_an_old_script_runs_as_before(tmp_path) -> None:
    """What a script of the old layout called still does what it did: the run, then its
    metrics, plots and report (experiment.rundir.execute had no ``finish`` to give)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from homeokinesis.experiment.config import scenario
        from homeokinesis.experiment.rundir import create, execute, finish

    import dataclasses

    cfg = dataclasses.replace(scenario("snake"), steps=200)
    sim = execute(create(cfg, tmp_path / "r"), 200, progress=False)
    assert sim.step == 200
    assert (tmp_path / "r" / "metrics.json").is_file()
    assert (tmp_path / "r" / "report.html").is_file()
    assert finish is importlib.import_module("homeokinesis.analysis.finish").finish
