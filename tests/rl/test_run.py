"""The rl command's run directory: a tiny end-to-end run, resume, determinism, bad input."""

import json
import zipfile

import pyarrow.parquet as pq
import pytest

pytest.importorskip("stable_baselines3")

from homeokinesis.cli import main
from homeokinesis.config import replace_path
from homeokinesis.rl import run as rl_run
from homeokinesis.rl.config import RLConfig

TINY = [
    "--set", "eval_every=100",
    "--set", "checkpoint_every=100",
    "--set", "eval_episodes=2",
    "--set", "explore.warmup_steps=50",
    "--set", "batch_size=16",
    "--set", "net_arch=[16]",
    "--quiet",
]  # fmt: skip


def _cfg(algo: str = "sac", steps: int = 300) -> RLConfig:
    cfg = RLConfig(
        env="InvertedPendulum-v5",
        algo=algo,
        steps=steps,
        eval_every=100,
        checkpoint_every=100,
        eval_episodes=2,
        batch_size=16,
        net_arch=(16,),
    )
    return replace_path(cfg, "explore.warmup_steps", 50)


def _tables(d):
    return [pq.read_table(d / "curves" / f).to_pylist() for f in ("train.parquet", "eval.parquet")]


def _policy(d, step):
    with zipfile.ZipFile(d / "checkpoints" / f"step-{step:010d}" / "model.zip") as z:
        return z.read("policy.pth"), z.read("actor.optimizer.pth")


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_cli_writes_a_run_directory(tmp_path, algo, capsys):
    out = tmp_path / "run"
    assert (
        main(
            [
                "rl",
                "InvertedPendulum-v5",
                "--algo",
                algo,
                "--steps",
                "200",
                "--out",
                str(out),
                *TINY,
            ]
        )
        == 0
    )
    for rel in ("config.toml", "meta.json", "manifest.json", "report.html", "summary.json"):
        assert (out / rel).is_file(), rel
    ck = out / "checkpoints" / "step-0000000200"
    for rel in (
        "model.zip",
        "replay_buffer.pkl",
        "envs.pkl",
        "state.json",
        "explorer/member-00.npz",
    ):
        assert (ck / rel).is_file(), rel
    assert not (out / "checkpoints" / "step-0000000100").exists()  # only the latest is kept
    train, ev = _tables(out)
    assert {r["step"] for r in ev} == {0, 100, 200} and len(ev) == 6
    assert train and all(0 < r["step"] <= 200 and r["length"] >= 1 for r in train)
    meta = json.loads((out / "meta.json").read_text())
    assert meta["torch"].startswith("2.13.0") and meta["explorer_senses"] == "joint"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["explorer_actions"] + summary["policy_actions"] == 200
    assert summary["explorer_actions"] >= 50  # the warm-up
    assert "data:image/svg+xml;base64," in (out / "report.html").read_text()
    files = json.loads((out / "manifest.json").read_text())["files"]
    assert "curves/eval.parquet" in files and "checkpoints/step-0000000200/model.zip" in files


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_resume_continues_bit_for_bit(tmp_path, algo):
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    a = rl_run.create(_cfg(algo), whole)
    a.train(progress=False)
    a.close()
    b = rl_run.create(_cfg(algo), cut)
    b.train(until=100, progress=False)  # as if stopped after its first checkpoint
    b.close()
    assert not (cut / "summary.json").exists()
    b = rl_run.resume(cut)
    assert b.model.num_timesteps == 100
    b.train(progress=False)
    b.close()
    assert _tables(whole) == _tables(cut)
    assert _policy(whole, 300) == _policy(cut, 300)


def test_identical_runs_are_identical(tmp_path):
    runs = []
    for name in ("one", "two"):
        r = rl_run.create(_cfg(steps=200), tmp_path / name)
        r.train(progress=False)
        r.close()
        runs.append(tmp_path / name)
    assert _tables(runs[0]) == _tables(runs[1])
    assert _policy(runs[0], 200) == _policy(runs[1], 200)


def test_cli_resume_extends_a_finished_run(tmp_path):
    out = tmp_path / "run"
    assert main(["rl", "InvertedPendulum-v5", "--steps", "100", "--out", str(out), *TINY]) == 0
    assert main(["rl", "--resume", str(out), "--steps", "200", "--quiet"]) == 0
    assert {r["step"] for r in _tables(out)[1]} == {0, 100, 200}
    assert "steps = 200" in (out / "config.toml").read_text()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["rl", "InvertedPendulum-v5", "--set", "explore.scheme=noisy"], "explore.scheme"),
        (["rl", "InvertedPendulum-v5", "--set", "eval_every=300"], "checkpoint_every"),
        (["rl", "InvertedPendulum-v5", "--set", "gama=0.9"], "gama"),
        (["rl", "NoSuchEnv-v9"], "NoSuchEnv"),
        (["rl", "CartPole-v1"], "not a Box"),
        (["rl", "InvertedPendulum-v5", "--set", "reward=forward"], "reward"),
        (["rl"], "env id"),
    ],
)
def test_bad_input_is_one_line(tmp_path, argv, message, capsys):
    assert main([*argv, "--out", str(tmp_path / "x"), "--steps", "10"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def test_resume_of_a_busy_or_foreign_directory(tmp_path, capsys):
    assert main(["rl", "--resume", str(tmp_path)]) == 2
    assert "not an RL run directory" in capsys.readouterr().err
    out = tmp_path / "run"
    run = rl_run.create(_cfg(steps=200), out)
    try:
        run.train(until=100, progress=False)  # a checkpoint, and the lock still held
        assert main(["rl", "InvertedPendulum-v5", "--out", str(out)]) == 2
        assert "not empty" in capsys.readouterr().err
        assert main(["rl", "--resume", str(out)]) == 2
        assert "pid" in capsys.readouterr().err  # names the holder
    finally:
        run.close()


def test_muscle_run_resumes_bit_for_bit(tmp_path):
    from homeokinesis.rl import myolegs

    if not myolegs.default_model().is_file():
        pytest.skip("the myo_sim models are not here")
    cfg = RLConfig(
        env=myolegs.ENV_ID,
        steps=160,
        max_episode_steps=30,  # episodes end (and the envs reset) inside every chunk
        eval_every=80,
        checkpoint_every=80,
        eval_episodes=1,
        batch_size=16,
        net_arch=(16,),
        force_scale=0.1,
    )
    cfg = replace_path(cfg, "explore.warmup_steps", 40)
    cfg = replace_path(cfg, "explore.intervention_proba", 0.2)
    a = rl_run.create(cfg, tmp_path / "whole")
    assert a.model.sensor_source == "info" and a.model.explorer.n_sensors == 80
    a.train(progress=False)
    a.close()
    b = rl_run.create(cfg, tmp_path / "cut")
    b.train(until=80, progress=False)
    b.close()
    b = rl_run.resume(tmp_path / "cut")
    b.train(progress=False)
    b.close()
    train, ev = _tables(tmp_path / "whole")
    assert len(train) >= 4 and any(r["explorer_steps"] for r in train[2:])
    assert _tables(tmp_path / "whole") == _tables(tmp_path / "cut")
    assert _policy(tmp_path / "whole", 160) == _policy(tmp_path / "cut", 160)


def test_test_episodes_and_interventions_in_the_curves(tmp_path):
    cfg = replace_path(_cfg(steps=300), "explore.intervention_proba", 1.0)
    cfg = replace_path(cfg, "explore.test_episode_every", 2)
    run = rl_run.create(cfg, tmp_path / "run")
    run.train(progress=False)
    run.close()
    train, _ = _tables(tmp_path / "run")
    # with probability 1 the explorer acts on every step but in test episodes (every 2nd)
    late = [r for r in train if r["step"] - r["length"] >= 50]  # begun after the warm-up
    assert any(r["test"] for r in late) and any(not r["test"] for r in late)
    for r in late:
        assert r["explorer_steps"] == (0 if r["test"] else r["length"])
    # every 2nd episode is a test episode; in the warm-up the explorer acts in them too
    for i, r in enumerate(train):
        assert r["test"] == (i % 2 == 1 and r["explorer_steps"] == 0)
    assert not any(r["test"] for r in train if r["step"] <= 50)


@pytest.mark.parametrize("rule", ["homeokinetic", "sox"])
def test_any_rule_explores(tmp_path, rule, capsys):
    out = tmp_path / rule
    argv = ["rl", "Pendulum-v1", "--rule", rule, "--scheme", "dep_only", "--steps", "100"]
    assert main([*argv, "--out", str(out), *TINY]) == 0
    assert 'rule = "' + rule + '"' in (out / "config.toml").read_text()
    assert json.loads((out / "summary.json").read_text())["explorer_actions"] == 100
    assert (out / "checkpoints" / "step-0000000100" / "explorer" / "member-00.npz").is_file()


def test_a_model_file_is_an_env(tmp_path):
    from pathlib import Path

    go2 = Path(__file__).resolve().parents[3] / "shared/models/menagerie/unitree_go2/scene.xml"
    if not go2.is_file():
        pytest.skip("the menagerie models are not here")
    out = tmp_path / "go2"
    argv = ["rl", str(go2), "--steps", "100", "--set", "max_episode_steps=40"]
    assert main([*argv, "--out", str(out), *TINY]) == 0
    meta = json.loads((out / "meta.json").read_text())
    assert meta["explorer_senses"] == "observation" and meta["action_shape"] == [12]
    train, ev = _tables(out)
    assert [r["length"] for r in train] == [40, 40] and ev[0]["length"] == 40
    assert any(r["return"] != 0 for r in train)  # the forward reward


def test_two_envs_resume_bit_for_bit(tmp_path):
    cfg = replace_path(_cfg(steps=200), "n_envs", 2)
    cfg = replace_path(cfg, "max_episode_steps", 30)
    cfg = replace_path(cfg, "explore.intervention_proba", 0.2)
    a = rl_run.create(cfg, tmp_path / "whole")
    a.train(progress=False)
    a.close()
    b = rl_run.create(cfg, tmp_path / "cut")
    b.train(until=100, progress=False)
    b.close()
    b = rl_run.resume(tmp_path / "cut")
    b.train(progress=False)
    b.close()
    train, _ = _tables(tmp_path / "whole")
    assert {r["env"] for r in train} == {0, 1}
    assert (tmp_path / "whole/checkpoints/step-0000000200/explorer/member-01.npz").is_file()
    assert _tables(tmp_path / "whole") == _tables(tmp_path / "cut")
    assert _policy(tmp_path / "whole", 200) == _policy(tmp_path / "cut", 200)


def test_the_run_commands_hand_an_rl_run_to_rl(tmp_path, capsys):
    """`resume` points to `rl --resume` in one line; `report` writes the curves' page,
    not the generic run page over it."""
    out = tmp_path / "run"
    assert main(["rl", "InvertedPendulum-v5", "--steps", "200", "--out", str(out), *TINY]) == 0
    capsys.readouterr()
    assert main(["resume", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"homeokinesis rl --resume {out}" in err
    page = (out / "report.html").read_text()
    (out / "report.html").unlink()
    assert main(["report", str(out)]) == 0
    assert (out / "report.html").read_text() == page


def test_an_extended_run_is_the_longer_run(tmp_path):
    """A finished 200-step run resumed to 300 steps equals a 300-step run: its replay
    buffer (200 transitions, as the shorter run allocated it) grows to 300 instead of
    overwriting its oldest transitions."""
    whole, short = tmp_path / "whole", tmp_path / "short"
    a = rl_run.create(_cfg(steps=300), whole)
    a.train(progress=False)
    a.close()
    b = rl_run.create(_cfg(steps=200), short)
    b.train(progress=False)
    b.close()
    b = rl_run.resume(short, steps=300)
    assert b.model.replay_buffer.buffer_size == 300
    b.train(progress=False)
    b.close()
    assert _tables(whole) == _tables(short)
    assert _policy(whole, 300) == _policy(short, 300)


def test_a_run_that_fails_to_start_leaves_its_out_as_it_was(tmp_path, monkeypatch):
    """An error while the agent is built leaves no claimed, half-written --out behind:
    the same command, once corrected, can use it."""

    def refuse(*args, **kwargs):
        raise RuntimeError("no agent today")

    monkeypatch.setattr(rl_run, "attach_explorer", refuse)
    new, empty = tmp_path / "new", tmp_path / "empty"
    empty.mkdir()
    for out in (new, empty):
        with pytest.raises(RuntimeError, match="no agent today"):
            rl_run.create(_cfg(steps=100), out)
    assert not new.exists()
    assert empty.is_dir() and not any(empty.iterdir())
    monkeypatch.undo()
    r = rl_run.create(_cfg(steps=100), new)  # free to use
    r.close()


def test_overwrite_replaces_only_a_run_and_never_a_running_one(tmp_path):
    """overwrite=True (the benchmark's restart of a run without a checkpoint) refuses a
    folder that is not a run directory, and one another process is writing."""
    from homeokinesis.errors import HomeokinesisError
    from homeokinesis.storage.lock import InUseError, RunLock

    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious")
    with pytest.raises(HomeokinesisError, match="not a run directory"):
        rl_run.create(_cfg(steps=100), mine, overwrite=True)
    assert (mine / "thesis.tex").read_text() == "precious"
    run_dir = tmp_path / "run"
    rl_run.create(_cfg(steps=100), run_dir).close()
    other = RunLock(run_dir, "rl")
    other.acquire()
    try:
        with pytest.raises(InUseError):
            rl_run.create(_cfg(steps=100), run_dir, overwrite=True)
        assert (run_dir / "config.toml").is_file()
    finally:
        other.release()
    r = rl_run.create(_cfg(steps=100), run_dir, overwrite=True)
    r.close()
    assert (run_dir / "meta.json").is_file()
