"""Run directories and self-describing checkpoints."""

import json
from dataclasses import asdict

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from scalar.envs.craftax import EnvConfig
from scalar.experiments.rundir import RunDir, RunDirError
from scalar.rl.checkpoint import CheckpointError, load_policy, read_meta, write_checkpoint


def _saved_fc(path, obs_dim=5, extra=None):
    from scalar.rl.networks import ActorCritic, ActorCriticConfig

    net_cfg = ActorCriticConfig(obs_dim=obs_dim, num_actions=3, hidden=8, depth=2)
    params = ActorCritic.from_config(net_cfg).init(jax.random.PRNGKey(0), jnp.zeros((1, obs_dim)))
    meta = {
        "algo": "ppo-fc",
        "network": net_cfg.to_dict(),
        "env": asdict(EnvConfig("craftax")),
        **(extra or {}),
    }
    return write_checkpoint(path, {"state": {"params": params}}, meta), net_cfg, params


def test_policy_rebuilds_from_its_directory_alone(tmp_path):
    from scalar.rl.networks import ActorCritic

    path, net_cfg, params = _saved_fc(tmp_path / "ck", extra={"frames": 7})
    assert not any(p.name.startswith(".tmp") for p in tmp_path.iterdir())
    policy, env, meta = load_policy(path)
    assert env == EnvConfig("craftax") and meta["frames"] == 7 and meta["algo"] == "ppo-fc"
    x = jnp.arange(10.0).reshape(2, 5)
    logits, _ = ActorCritic.from_config(net_cfg).apply(params, x)
    key = jax.random.PRNGKey(3)
    actions, carry = policy.act(key, x, policy.init(2))
    np.testing.assert_array_equal(actions, jax.random.categorical(key, logits))
    assert carry == ()


def test_unknown_format_and_incomplete_checkpoints_are_rejected(tmp_path):
    path, _, _ = _saved_fc(tmp_path / "ck", obs_dim=2)
    meta = json.loads((path / "meta.json").read_text())
    (path / "meta.json").write_text(json.dumps({**meta, "format_version": 99}))
    with pytest.raises(CheckpointError, match="format 99"):
        load_policy(path)
    (path / "meta.json").write_text(json.dumps({**meta, "algo": "ppo-xyz"}))
    with pytest.raises(CheckpointError, match="unknown algorithm 'ppo-xyz'"):
        load_policy(path)
    (tmp_path / "half").mkdir()
    with pytest.raises(CheckpointError, match="not a complete checkpoint"):
        load_policy(tmp_path / "half")


def test_replacing_a_checkpoint_never_leaves_none(tmp_path, monkeypatch):
    """A crash between moving the old copy aside and renaming the new one into place:
    readers find the old copy, and the next write cleans it up."""
    import os

    path, _, _ = _saved_fc(tmp_path / "ck", extra={"frames": 1})
    real_replace = os.replace
    calls = []

    def crash_on_second(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError("simulated crash")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", crash_on_second)
    with pytest.raises(OSError, match="simulated"):
        _saved_fc(tmp_path / "ck", extra={"frames": 2})
    monkeypatch.setattr(os, "replace", real_replace)
    assert not path.exists()
    assert read_meta(path)["frames"] == 1  # the moved-aside copy is still read
    _saved_fc(tmp_path / "ck", extra={"frames": 3})
    assert read_meta(path)["frames"] == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck"]


def test_rundir_refuses_to_overwrite_and_unfinished_runs(tmp_path):
    run = RunDir.create(tmp_path / "r", {"a": 1})
    with pytest.raises(RunDirError, match="not empty"):
        RunDir.create(tmp_path / "r", {"a": 2})
    assert RunDir.open(tmp_path / "r").config == {"a": 1}  # nothing was lost
    with pytest.raises(RunDirError, match="not a finished run"):
        run.require_finished()
    run.set_status("finished")
    with pytest.raises(RunDirError, match="no checkpoint"):
        run.require_finished()
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "config.json").write_text("{not json")
    (tmp_path / "bad" / "status.json").write_text("{}")
    with pytest.raises(RunDirError, match="unreadable"):
        RunDir.open(tmp_path / "bad")


def test_run_files_get_the_mode_open_would_give_them(tmp_path):
    """Atomic writes go through ``mkstemp``, whose files are 0600: a run's files (and a
    report) must be readable by whoever could read a file the user wrote with ``open``."""
    from scalar.experiments.rundir import write_text_atomic

    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    RunDir.create(tmp_path / "r", {"a": 1}).set_status("finished")
    write_text_atomic(tmp_path / "report.html", "<html></html>")
    for name in ("r/config.json", "r/status.json", "report.html"):
        mode = (tmp_path / name).stat().st_mode & 0o777
        assert mode == plain.stat().st_mode & 0o777, (name, oct(mode))
    assert (tmp_path / "report.html").read_text() == "<html></html>"


def test_one_process_owns_a_run(tmp_path):
    run = RunDir.create(tmp_path / "run", {"algo": "ppo-fc"})
    with pytest.raises(RunDirError, match="not empty"):
        RunDir.create(tmp_path / "run", {"algo": "ppo-fc"})
    other = RunDir.open(tmp_path / "run")
    with pytest.raises(RunDirError, match="in use by another scalar process"):
        other.acquire()
    run.release()
    other.acquire()  # once the owner lets go, the run can be taken over
    other.release()
    names = {p.name for p in (tmp_path / "run").iterdir()}
    assert names == {"config.json", "status.json", ".lock"}  # no stray temp files


def test_a_dead_owner_frees_the_run_and_a_live_one_keeps_it(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    path = tmp_path / "run"
    code = (
        "import sys, time\n"
        "from scalar.experiments.rundir import RunDir\n"
        f"RunDir.create({str(path)!r}, {{'algo': 'ppo-fc'}})\n"
        "print('owned', flush=True)\n"
        "time.sleep(600)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "owned"
        with pytest.raises(RunDirError, match=rf"pid {proc.pid}"):
            RunDir.open(path).acquire()
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    deadline = time.time() + 10
    while True:  # the kernel drops the lock with the process
        try:
            RunDir.open(path).acquire().release()
            break
        except RunDirError:
            assert time.time() < deadline
            time.sleep(0.05)


def test_an_empty_directory_or_a_stale_lock_is_a_fresh_run(tmp_path):
    (tmp_path / "a").mkdir()
    RunDir.create(tmp_path / "a", {"algo": "x"}).release()
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / ".lock").write_text("123")
    RunDir.create(tmp_path / "b", {"algo": "x"}).release()
    assert json.loads((tmp_path / "b" / "status.json").read_text())["state"] == "running"


@pytest.mark.parametrize(
    "status, words",
    [
        ("[1, 2]", "a JSON list, not an object"),
        ('"running"', "a JSON str"),
        (b"\xff\xfe", "unreadable"),
    ],
)
def test_run_files_of_the_wrong_kind_are_run_dir_errors(tmp_path, status, words):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text('{"algo": "ppo-fc"}')
    target = run / "status.json"
    target.write_bytes(status) if isinstance(status, bytes) else target.write_text(status)
    with pytest.raises(RunDirError, match=words):
        RunDir.open(run)


def test_a_hundred_races_for_one_directory_have_one_owner_each(tmp_path):
    """Two processes create a run on the same --out at the same moment, 100 times:
    every time exactly one owns it, the other is refused, and config.json is the owner's.
    The racers are forked from a small process of their own (``racer.py``)."""
    import subprocess
    import sys
    from pathlib import Path

    racer = Path(__file__).with_name("racer.py")
    done = subprocess.run(
        [sys.executable, str(racer), str(tmp_path), "100"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    races = [json.loads(line) for line in done.stdout.splitlines()]
    assert len(races) == 100
    for i, race in enumerate(races):
        assert race["said"] == ["owner", "refused"], (i, race)
        owner = json.loads((Path(race["path"]) / "config.json").read_text())["who"]
        assert owner in race["pids"]
