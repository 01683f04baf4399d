"""The command line's messages for a new user: --version, a misspelt scenario, the
settings list, demo's help, view's next step, plot and view of a folder that is no run."""

from __future__ import annotations

from pathlib import Path

import pytest

from homeokinesis import __version__
from homeokinesis.cli import main


def test_version(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"homeokinesis {__version__}"


@pytest.mark.parametrize(
    "command", [["run"], ["sweep", "--steps", "10"], ["list", "--settings", "--scenario"]]
)
def test_a_misspelt_scenario_gets_a_suggestion(capsys, tmp_path, command):
    rc = main(
        [*command, "snak", "--out", str(tmp_path / "x")]
        if command[0] != "list"
        else [*command, "snak"]
    )
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith(
        "homeokinesis: error: unknown scenario 'snak' (did you mean 'snake'?); valid:"
    )
    assert err.count("\n") == 1 and not (tmp_path / "x").exists()


def test_a_far_name_gets_none(capsys):
    assert main(["run", "qqqq"]) == 2
    err = capsys.readouterr().err
    assert "unknown scenario 'qqqq'; valid: snake" in err and "did you mean" not in err


def test_settings_of_another_rule_alone_and_readable(capsys):
    assert main(["list", "--settings", "--rule", "dep"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("settings of scenario 'snake' with rule 'dep'")
    assert "scenarios:" not in out and "robots (body.robot):" not in out
    assert "Placement(" not in out and "(" not in out.split("agents", 1)[1].split("\n")[0]
    agents = next(line for line in out.splitlines() if line.split()[:1] == ["agents"])
    assert '[{"prefix": "snake0", "pos": null, "yaw": null}]' in agents
    assert "controller.urate" in out  # DEP's own settings


def test_the_plain_list_says_how_to_see_settings(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "scenarios:" in out and "homeokinesis list --settings" in out


def test_demo_explains_its_table_and_options(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    text = capsys.readouterr().out
    for option in ("--steps", "--seed", "--n"):
        line = next(x for x in text.splitlines() if x.strip().startswith(option))
        assert len(line.split()) > 2, f"{option} has no help"
    assert main(["demo", "--steps", "200", "--n", "2"]) == 0
    out = capsys.readouterr().out
    assert "rho(L), the spectral radius" in out and "max|C|" in out
    assert len([line for line in out.splitlines() if line.strip()[:1].isdigit()]) == 10


@pytest.mark.parametrize("command", ["plot", "view"])
def test_a_folder_that_is_no_run(capsys, tmp_path, command):
    assert main([command, str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"homeokinesis: error: {tmp_path} is not a run directory; `homeokinesis {command}` "
        "takes a run directory (one that `homeokinesis run` wrote)\n"
    )
    assert main([command, str(tmp_path / "missing")]) == 2
    assert "missing does not exist;" in capsys.readouterr().err


def test_view_says_how_to_open_the_recording(capsys, tmp_path, monkeypatch):
    from homeokinesis.watch import live

    (tmp_path / "config.toml").write_text('scenario = "snake"\n')
    monkeypatch.setattr(live, "view_run", lambda run_dir, to: Path(run_dir) / "run.rrd")
    assert main(["view", str(tmp_path)]) == 0
    out, err = capsys.readouterr()
    assert out == f"{tmp_path / 'run.rrd'}\n"
    assert f"`rerun {tmp_path / 'run.rrd'}`" in err


def test_a_bad_grid_value_names_no_folder(capsys, tmp_path):
    out = tmp_path / "sweep"
    rc = main(["sweep", "snake", "--grid", "controller.eps_c=0.1,abc", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "sweep folder" not in err and not out.exists()
    assert "grid point controller.eps_c=abc" in err
