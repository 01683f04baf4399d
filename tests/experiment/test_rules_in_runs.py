"""Every registered learning rule runs in every scenario through the one interface."""

import dataclasses
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from homeokinesis.cli import main
from homeokinesis.config import from_mapping
from homeokinesis.controllers import RULES
from homeokinesis.errors import ConfigError
from homeokinesis.run import rundir
from homeokinesis.run.config import RunConfig, build_config
from homeokinesis.storage.tomlfile import load_config_file

ALL = sorted(RULES)


def read_all(run_dir: Path, stream: str) -> dict[str, np.ndarray]:
    files = sorted((run_dir / "timeseries").glob(f"{stream}-*.parquet"))
    tables = [pq.read_table(f) for f in files]
    return {c: np.concatenate([t[c].to_numpy() for t in tables]) for c in tables[0].column_names}


def short(name: str, rule: str, **kw) -> RunConfig:
    cfg = build_config(name, settings=[("controller.rule", rule)])
    base = dict(steps=600, chunk_steps=300, checkpoint_every=300, param_log_every=10)
    return dataclasses.replace(cfg, **{**base, **kw})


@pytest.mark.parametrize("rule", ALL)
def test_a_rule_is_picked_by_one_setting_and_logged_by_its_own_names(rule, tmp_path):
    cfg = short("snake", rule)
    assert cfg.controller.rule == rule
    sim = rundir.create(cfg, tmp_path / "r")
    sim.run(cfg.steps)
    ctrl = sim.agents[0].controller
    sig, par = read_all(tmp_path / "r", "signals"), read_all(tmp_path / "r", "params")
    for name in ctrl.stats_names():
        assert f"snake0/{name}" in sig
    for name, value in ctrl.params().items():
        first = f"snake0/{name}0_0" if value.ndim == 2 else f"snake0/{name}0"
        assert first in par, first
    # the last logged row of C is the controller's C at that step's start (logged before
    # the step); so check the shape of the logged stream and its finiteness
    assert np.all(np.isfinite(par["snake0/C0_0"]))
    assert len(sig["step"]) == cfg.steps
    # every matrix of the rule is plotted, by its own name
    from homeokinesis.analysis.metrics import write_metrics
    from homeokinesis.analysis.plots import make_plots

    write_metrics(tmp_path / "r")
    assert tmp_path / "r" / "plots" / "parameters.svg" in make_plots(tmp_path / "r")
    # config.toml names the rule and reads back to the same config
    back = from_mapping(RunConfig, load_config_file(tmp_path / "r" / "config.toml"))
    assert back == cfg


@pytest.mark.parametrize("rule", ALL)
def test_resume_with_any_rule_equals_the_uninterrupted_run(rule, tmp_path):
    cfg = short("snake", rule)
    full = rundir.create(cfg, tmp_path / "full")
    full.run(cfg.steps)
    part = rundir.create(cfg, tmp_path / "part")
    part.run(300)
    resumed = rundir.resume(tmp_path / "part")
    resumed.run(cfg.steps)
    a, b = read_all(tmp_path / "full", "signals"), read_all(tmp_path / "part", "signals")
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k


@pytest.mark.parametrize("rule", ALL)
def test_fused_and_separate_paths_agree_for_any_rule(rule, tmp_path):
    cfg = short("snake", rule, steps=300, checkpoint_every=300)
    fused = rundir.create(cfg, tmp_path / "fused")
    separate = rundir.create(cfg, tmp_path / "separate")
    separate.fuse = False
    for sim in (fused, separate):
        sim.run(cfg.steps)
    a, b = read_all(tmp_path / "fused", "signals"), read_all(tmp_path / "separate", "signals")
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k


@pytest.mark.parametrize("rule", ALL)
def test_the_stamper_runs_with_any_rule(rule, tmp_path):
    cfg = short("stamper", rule, steps=300, checkpoint_every=300)
    sim = rundir.create(cfg, tmp_path / "s")
    sim.run(cfg.steps)
    assert sim.agents[0].controller.rule == rule
    assert sim.mujoco_warnings() == {}


def test_an_unknown_rule_is_an_error_naming_the_valid_ones(capsys):
    with pytest.raises(ConfigError, match="controller.rule = 'sux' is not valid.*homeokinetic"):
        build_config("snake", settings=[("controller.rule", "sux")])
    assert main(["run", "snake", "--steps", "10", "--set", "controller.rule=sux"]) == 2
    assert "choose one of" in capsys.readouterr().err


def test_a_setting_of_another_rule_is_an_error_naming_the_rules_keys():
    with pytest.raises(ConfigError, match="controller.urate: unknown setting.*valid keys"):
        build_config("snake", settings=[("controller.urate", "0.1")])


def test_the_rule_in_a_config_file_is_applied_first(tmp_path):
    other = next((r for r in ALL if r != "homeokinetic"), "homeokinetic")
    f = tmp_path / "c.toml"
    f.write_text(f'steps = 50\n[controller]\nrule = "{other}"\n')
    cfg = build_config("snake", file=load_config_file(f))
    assert cfg.controller.rule == other and cfg.steps == 50


def test_list_settings_with_a_rule_shows_its_settings(capsys):
    for rule in ALL:
        assert main(["list", "--settings", "--rule", rule]) == 0
        out = capsys.readouterr().out
        assert f"with rule {rule!r}" in out
        assert any(x.strip().startswith("controller.rule ") for x in out.splitlines())
