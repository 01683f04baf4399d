"""The summary's hints: which metrics give which hint, and the red of a reset."""

from __future__ import annotations

import json

from homeokinesis.analysis.hints import hint_lines, hints
from homeokinesis.analysis.metrics import write_metrics

HEALTHY = {
    "robot": "model",
    "mujoco_resets": 0,
    "chatter_fraction": 0.01,
    "saturation_fraction_mean": 0.1,
    "dead": False,
}


def kinds(m: dict) -> list[str]:
    return [h.kind for h in hints(m)]


def test_a_healthy_run_gets_no_hint():
    assert hints(HEALTHY) == []
    assert hints({}) == []  # metrics of an agent without these measures


def test_each_problem_its_hint_with_what_to_try():
    m = {
        **HEALTHY,
        "mujoco_resets": 3,
        "mujoco_reset_first_step": 1200,
        "chatter_fraction": 0.08,
        "chatter_fraction_max": 0.2,
        "chatter_motor": "hip",
        "saturation_fraction_mean": 0.7,
        "dead": True,
    }
    got = hints(m)
    assert [h.kind for h in got] == ["resets", "chatter", "saturation", "dead"]
    resets, chatter, saturation, dead = (h.text for h in got)
    assert "3 time(s), the first by step 1200" in resets and "world.timestep" in resets
    assert got[0].severe and not any(h.severe for h in got[1:])
    assert "8.0 %" in chatter and "hip, 20.0 %" in chatter
    assert "model.motor_scale" in chatter and "model.sensors=joint_position" in chatter
    assert "70.0 %" in saturation
    assert "5000 steps" in dead and "model.motor_scale" in dead


def test_the_thresholds_are_strict():
    assert kinds({**HEALTHY, "chatter_fraction": 0.05}) == []
    assert kinds({**HEALTHY, "chatter_fraction": 0.0501}) == ["chatter"]
    assert kinds({**HEALTHY, "saturation_fraction_mean": 0.5}) == []
    assert kinds({**HEALTHY, "saturation_fraction_mean": 0.51}) == ["saturation"]
    assert kinds({**HEALTHY, "chatter_fraction": None, "dead": None}) == []


def test_several_agents_are_named_and_the_stamper_is_dead_by_its_rocking():
    m = {
        "mujoco_resets": 0,
        "agents": {
            "a0": {**HEALTHY, "robot": "stamper", "dead": True},
            "a1": {**HEALTHY, "chatter_fraction": 0.3},
        },
    }
    got = hints(m)
    assert [h.text.split(":")[0] for h in got] == ["a0", "a1"]
    assert "rocking amplitude" in got[0].text and "model." not in got[0].text


def test_red_only_on_a_terminal():
    m = {**HEALTHY, "mujoco_resets": 1, "mujoco_reset_first_step": 5}
    assert hint_lines(m, color=True)[0].startswith("\033[31m")
    assert "\033" not in hint_lines(m, color=False)[0]


def test_the_summary_prints_the_hints_of_a_run(model_run, capsys):
    from homeokinesis.cli import _summary

    write_metrics(model_run)
    _summary(model_run)
    out = capsys.readouterr().out
    assert "MuJoCo reset the simulation 1 time(s), the first by step 3000" in out
    assert "\033" not in out  # captured: not a terminal
    assert json.loads((model_run / "metrics.json").read_text())["mujoco_resets"] == 1
