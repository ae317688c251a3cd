"""Data-parallel training (torchrun's way, two ranks on localhost over gloo): the ranks keep the
same networks and normalisers, draw their own episodes, count frames globally, and rank 0 alone
writes a checkpoint that both resume from."""

import os
import socket

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from tasktokens.checkpoints import load_checkpoint
from tasktokens.envs import make_env
from tasktokens.modules.actors import make_critic, make_mlp_actor
from tasktokens.training.distributed import gather_batch, world
from tasktokens.training.ppo import PPOConfig, train_ppo

pytestmark = pytest.mark.slow  # two processes, each importing torch, torchrl and mujoco


def _rank(rank: int, port: int, run_dir: str, total_frames: int) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE="2")
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=2)
    try:
        env = make_env("direction", 2, seed=0)
        torch.manual_seed(rank)  # unlike networks: the run must start both from rank 0's
        actor, critic = make_mlp_actor(env, (16,)), make_critic(env, (16,))
        config = PPOConfig(total_frames=total_frames, frames_per_batch=64, minibatch=32, epochs=1)
        out = train_ppo(env, actor, critic, config, run_dir, progress=False)
        state = {"actor": actor.state_dict(), "critic": critic.state_dict(), "frames": out["frames"],
                 "seed": env.base_env.rng.initial_seed(), "world": world()}
        torch.save(state, os.path.join(run_dir, f"rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _two_ranks(run_dir, total_frames: int) -> list[dict]:
    mp.spawn(_rank, args=(_free_port(), str(run_dir), total_frames), nprocs=2, join=True)
    return [torch.load(run_dir / f"rank{r}.pt", weights_only=False) for r in range(2)]


def test_two_ranks_train_one_run_and_resume_it(tmp_path):
    ranks = _two_ranks(tmp_path, 256)
    assert [r["world"] for r in ranks] == [(0, 2), (1, 2)]
    assert [r["frames"] for r in ranks] == [256, 256]  # 2 ranks x 64 frames a batch, counted once
    for name in ("actor", "critic"):  # the same networks and normalisers on both ranks
        for key, value in ranks[0][name].items():
            torch.testing.assert_close(value, ranks[1][name][key], msg=f"{name}.{key}")
    assert ranks[0]["seed"] != ranks[1]["seed"]  # each rank's envs draw their own episodes
    assert load_checkpoint(tmp_path / "checkpoint.pt")["frames"] == 256
    resumed = _two_ranks(tmp_path, 384)
    assert [r["frames"] for r in resumed] == [384, 384]


def test_gather_batch_is_the_batch_itself_in_one_process():
    from tensordict import TensorDict

    td = TensorDict({"x": torch.arange(4.0), "done": torch.tensor([True, False, True, False])}, batch_size=[4])
    assert gather_batch(td) is td


def test_torchrun_trains_from_the_command_line_and_rank_0_reports_once(tmp_path):
    import subprocess
    import sys

    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "--master-port", str(_free_port()),
           "-m", "tasktokens.cli", "train", "--task", "direction", "--method", "ppo", "--frames", "256", "--envs", "2",
           "--eval-envs", "2", "--run-dir", str(run), "--threads", "1"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.count("direction / ppo after 256 frames") == 1
    assert "256/256" in out.stderr  # the bar counts every rank's frames, as its total does
    assert load_checkpoint(run / "checkpoint.pt")["frames"] == 256


def _distill_rank(rank: int, port: int, run_dir: str) -> None:
    from tasktokens.envs import MotionLibrary
    from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel
    from tasktokens.modules.expert import make_tracking_expert
    from tasktokens.training.distill import DistillConfig, distill

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=2)
    try:
        env = make_env("tracking", 2, seed=0, priors="jc+text", motion=MotionLibrary(["walk"]))
        torch.manual_seed(0)
        expert = make_tracking_expert(env, hidden=(16,))
        torch.manual_seed(rank)
        student = BehaviorFoundationModel(BFMConfig.tiny())
        out = distill(env, expert, student, DistillConfig(total_frames=128, steps_per_iteration=16, minibatch=32),
                      run_dir, progress=False)
        torch.save({"student": student.state_dict(), "frames": out["frames"]}, os.path.join(run_dir, f"rank{rank}.pt"))
    finally:
        dist.destroy_process_group()


def test_two_ranks_distill_one_student(tmp_path):
    mp.spawn(_distill_rank, args=(_free_port(), str(tmp_path)), nprocs=2, join=True)
    ranks = [torch.load(tmp_path / f"rank{r}.pt", weights_only=False) for r in range(2)]
    assert [r["frames"] for r in ranks] == [128, 128]  # 2 ranks x 2 envs x 16 steps a batch, 2 batches
    for key, value in ranks[0]["student"].items():
        torch.testing.assert_close(value, ranks[1]["student"][key], msg=key)
    assert (tmp_path / "student.pt").exists()
