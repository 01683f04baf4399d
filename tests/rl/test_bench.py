"""benchmarks/bench_rl.py at a tiny budget: the runs, the skip and the table's statistics."""

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_rl.py"
TINY = [
    "--set", "eval_every=50",
    "--set", "checkpoint_every=50",
    "--set", "eval_episodes=2",
    "--set", "explore.warmup_steps=30",
    "--set", "batch_size=16",
    "--set", "net_arch=[16]",
]  # fmt: skip


def _bench():
    spec = importlib.util.spec_from_file_location("bench_rl", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_bench_table_from_the_runs(tmp_path, monkeypatch, capsys):
    bench = _bench()
    argv = ["bench_rl.py", "--root", str(tmp_path), "--tasks", "InvertedPendulum-v5"]
    argv += ["--seeds", "0,1", "--steps", "100", "--quiet", *TINY]
    monkeypatch.setattr(sys, "argv", argv)
    assert bench.main() == 0
    rows = json.loads((tmp_path / "table.json").read_text())
    assert [(r["arm"], r["seeds"]) for r in rows] == [("dep", 2), ("none", 2)]
    for r in rows:
        finals = []
        for seed in (0, 1):
            d = tmp_path / "InvertedPendulum-v5" / r["arm"] / f"seed-{seed}"
            finals.append(json.loads((d / "summary.json").read_text())["final_eval_mean"])
        assert r["finals"] == finals
        mean, sd = np.mean(finals), np.std(finals, ddof=1)
        half = 12.706 * sd / math.sqrt(2)  # Student's t, 1 degree of freedom
        assert r["final_mean"] == pytest.approx(mean)
        assert r["ci95"] == pytest.approx([mean - half, mean + half])
    assert rows[0]["explorer_share"] > 0 and rows[1]["explorer_share"] is None
    assert (tmp_path / "curves.png").stat().st_size > 1000
    assert "| InvertedPendulum-v5 | dep | 2 | 100 |" in (tmp_path / "table.md").read_text()
    # a second call finds every run finished and trains nothing
    capsys.readouterr()
    assert bench.main() == 0
    assert "starting" not in capsys.readouterr().err
