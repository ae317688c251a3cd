"""Bad input as a hostile user gives it: every case ends in one clear line (exit code 2) or a
refusal that names the problem, before any work, and nothing is lost or executed."""

import errno
import os
from pathlib import Path

import numpy as np
import pytest
import torch

from tasktokens import checkpoints
from tasktokens.checkpoints import CheckpointError, atomic_save, load_checkpoint, run_dir_lock
from tasktokens.envs import make_env
from tasktokens.stopping import interrupt_behind
from tasktokens.training.loggers import drop_rows_after

REAL_CHECKPOINT = Path(__file__).resolve().parents[1] / "reference_runs" / "direction" / "ppo" / "checkpoint.pt"
MARKER = Path("/tmp/tasktokens_hostile_pwned")


class _RunsCode:
    """Pickles into a call of os.system: what a checkpoint from someone else could hold."""

    def __reduce__(self):
        return os.system, (f"touch {MARKER}",)


def _bad_file(kind: str, folder: Path) -> Path:
    path = folder / f"{kind}.pt"
    if kind == "truncated":
        data = REAL_CHECKPOINT.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "random":
        path.write_bytes(np.random.default_rng(0).bytes(4096))
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "directory":
        path.mkdir()
    elif kind == "runs_code":
        torch.save({"metadata": {"task": "direction"}, "payload": _RunsCode()}, path)
    return path


BAD_FILES = {"truncated": "corrupt or truncated", "random": "not a torch checkpoint|corrupt or truncated",
             "empty": "is empty", "directory": "is a directory", "runs_code": "could run code when loaded; refused"}
COMMANDS = {
    "eval": lambda ck, tmp: ["eval", str(ck), "--envs", "1"],
    "sweep": lambda ck, tmp: ["sweep", str(ck), "--envs", "1", "--out", str(tmp / "sweep")],
    "eval-tracking": lambda ck, tmp: ["eval-tracking", str(ck), "--steps", "1"],
    "render": lambda ck, tmp: ["render", str(ck), str(tmp / "x.mp4"), "--steps", "1"],
}


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_command_refuses_every_unreadable_checkpoint_in_one_line(command, kind, tmp_path, cli_fails):
    MARKER.unlink(missing_ok=True)
    checkpoint = _bad_file(kind, tmp_path)
    cli_fails(COMMANDS[command](checkpoint, tmp_path), BAD_FILES[kind])
    assert not MARKER.exists()  # the pickled call never ran


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
def test_train_refuses_to_resume_an_unreadable_checkpoint(kind, tmp_path, cli_fails):
    run = tmp_path / "run"
    run.mkdir()
    bad = _bad_file(kind, tmp_path)
    (run / "checkpoint.pt").symlink_to(bad) if kind == "directory" else bad.rename(run / "checkpoint.pt")
    cli_fails(["train", "--task", "direction", "--run-dir", str(run), "--frames", "64"], BAD_FILES[kind])


def _table(tmp: Path) -> list[tuple[list[str], str]]:
    """(argv, what stderr says): every bad argument, refused before anything is built."""
    (tmp / "a_file").write_text("")
    train = ["train", "--task", "direction", "--run-dir", str(tmp / "run")]
    return [
        (train + ["--envs", "-1"], r"argument --envs: must be >= 1, got -1"),
        (train + ["--envs", "0"], r"argument --envs: must be >= 1, got 0"),
        (train + ["--frames", "0"], r"argument --frames: must be >= 1"),
        (train + ["--eval-envs", "0"], r"argument --eval-envs: must be >= 1"),
        (train + ["--threads", "-1"], r"argument --threads: must be >= 0"),
        (train + ["--envs", "two"], r"argument --envs: expected a whole number, got 'two'"),
        (train + ["--device", "gpu0"], r"argument --device: not a torch device: 'gpu0'"),
        *([(train + ["--device", "cuda"], r"argument --device: 'cuda': this machine has no CUDA device")]
          if not torch.cuda.is_available() else []),
        (["train", "--task", "direction", "--run-dir", str(tmp / "a_file")], r"a_file is a file, not a directory"),
        (["sweep", "--jc", "direction", "--friction", "1.0,-0.4"], r"argument --friction: scale factors must be positive"),
        (["sweep", "--jc", "direction", "--gravity", "nan"], r"argument --gravity: scale factors must be positive"),
        (["eval", "--jc", "direction", "--out", str(tmp / "a_file" / "x.json")], r"is not a writable directory"),
        (["eval", "--jc", "direction", "--envs", "0"], r"argument --envs: must be >= 1"),
        (["pretrain-expert", "--envs", "0"], r"argument --envs: must be >= 1"),
        (["pretrain-distill", "--minibatch", "-5"], r"argument --minibatch: must be >= 1"),
        (["eval-tracking", str(tmp / "missing.pt")], r"no checkpoint at .*missing.pt"),
    ]


def test_every_bad_argument_is_one_line_naming_the_flag(tmp_path, cli_fails):
    for argv, pattern in _table(tmp_path):
        cli_fails(argv, pattern)


def test_an_unwritable_run_dir_is_named_as_such(tmp_path, cli_fails, monkeypatch):
    run = tmp_path / "locked"
    run.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: False if Path(path) == run else real_access(path, mode))
    cli_fails(["train", "--task", "direction", "--run-dir", str(run)], r"locked is not writable")


def test_a_second_trainer_on_a_run_dir_is_refused_with_the_holders_pid(tmp_path, cli_fails):
    run = tmp_path / "run"
    with run_dir_lock(run):
        err = cli_fails(["pretrain-expert", "--run-dir", str(run), "--frames", "64", "--envs", "2", "--minibatch", "32"],
                        r"in use by another trainer \(pid \d+\)")
        assert str(os.getpid()) in err
    with run_dir_lock(run):  # released with its holder: the next trainer gets it
        pass


def test_debug_shows_the_traceback(tmp_path):
    from tasktokens.cli import main

    with pytest.raises(CheckpointError):
        main(["--debug", "eval", str(_bad_file("empty", tmp_path)), "--envs", "1"])


def test_a_stop_that_torchrl_turned_into_another_error_exits_as_the_stop(monkeypatch, stop_inside_a_library):
    from tasktokens.cli import main

    monkeypatch.setattr("tasktokens.cli._pretrain_expert", stop_inside_a_library)
    with pytest.raises(SystemExit, match="signal 15") as stop:
        main(["pretrain-expert"])
    assert stop.value.__cause__ is None and stop.value.__suppress_context__  # no chained traceback


def _error_while_handling_another() -> None:
    try:
        raise KeyError("a")
    except KeyError:
        raise ValueError("b")


def test_interrupt_behind_finds_only_a_stop(stop_inside_a_library):
    with pytest.raises(RuntimeError) as stopped:
        stop_inside_a_library()
    assert isinstance(interrupt_behind(stopped.value), SystemExit)
    with pytest.raises(ValueError) as failed:
        _error_while_handling_another()
    assert interrupt_behind(failed.value) is None


def test_a_full_disk_keeps_the_old_checkpoint_and_leaves_no_temp_file(tmp_path, monkeypatch):
    path = tmp_path / "checkpoint.pt"
    atomic_save({"frames": 1}, path)

    def full_disk(record, f):
        f.write(b"x" * 1000)  # part of a file, then the disk is full
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(checkpoints.torch, "save", full_disk)
    with pytest.raises(OSError, match="no space left on the device to write .*checkpoint.pt"):
        atomic_save({"frames": 2}, path)
    monkeypatch.undo()
    assert load_checkpoint(path) == {"frames": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.pt"]


def test_saves_do_not_share_a_temp_file(tmp_path, monkeypatch):
    seen = []
    real_save = torch.save
    def save(record, f):
        seen.append(os.readlink(f"/proc/self/fd/{f.fileno()}"))
        real_save(record, f)

    monkeypatch.setattr(checkpoints.torch, "save", save)
    atomic_save({"a": 1}, tmp_path / "c.pt")
    atomic_save({"a": 2}, tmp_path / "c.pt")
    assert len(set(seen)) == 2 and load_checkpoint(tmp_path / "c.pt") == {"a": 2}


@pytest.mark.parametrize("value", [float("nan"), float("inf"), 1e9])
def test_set_state_refuses_non_finite_and_exploding_states(value):
    env = make_env("upright", 2, reset_mode="stand").base_env
    env.reset()
    qpos, qvel = env.sim.qpos[:, : env.nq_humanoid].copy(), env.sim.qvel[:, : env.nv_humanoid].copy()
    qvel[1, 3] = value
    with pytest.raises(ValueError, match=r"envs \[1\] are non-finite or exploding"):
        env.set_state(np.arange(2), qpos, qvel)


def test_actions_missing_complex_or_bfloat16():
    env = make_env("upright", 2, reset_mode="stand")
    td = env.reset()
    with pytest.raises(ValueError, match="has no 'action' entry"):
        env.step(td.clone())
    with pytest.raises(ValueError, match="action must be real, got torch.complex64"):
        env.step(td.clone().set("action", torch.zeros(2, 28, dtype=torch.complex64)))
    out = env.step(td.clone().set("action", torch.zeros(2, 28, dtype=torch.bfloat16)))
    assert not out["next", "invalid_action"].any()


def test_counts_of_any_integral_type_and_nothing_else():
    assert make_env("upright", np.int64(3), reset_mode="stand").batch_size == (3,)
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match="num_envs must be a positive whole number"):
            make_env("upright", bad, reset_mode="stand")


def test_a_resumed_run_drops_the_rows_logged_after_its_checkpoint(tmp_path):
    scalars = tmp_path / "ppo" / "scalars"
    scalars.mkdir(parents=True)
    (scalars / "reward.csv").write_text("64,1.0\n128,2.0\n192,3.0\n")
    drop_rows_after(tmp_path / "ppo", 128)
    assert (scalars / "reward.csv").read_text() == "64,1.0\n128,2.0\n"


def test_the_next_trainer_removes_the_temp_file_of_a_killed_save(tmp_path):
    (tmp_path / ".checkpoint.pt.abc123.tmp").write_bytes(b"half a checkpoint")
    with run_dir_lock(tmp_path):
        assert not list(tmp_path.glob(".*.tmp"))
