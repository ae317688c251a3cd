"""The example scripts run end to end (tiny settings, a tiny random BFM) as a user would run them."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from tasktokens.modules import BFMConfig, BehaviorFoundationModel, save_bfm

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TINY = BFMConfig(width=16, layers=1, heads=2, ffn=32, token_hidden=(16,), prior_hidden=(16,),
                 posterior_hidden=(32,), decoder_hidden=(32,))


@pytest.fixture(scope="module")
def tiny_bfm(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("bfm") / "bfm.pt"
    save_bfm(BehaviorFoundationModel(TINY), path)
    return path


@pytest.mark.parametrize("script, args, expect", [
    ("train_task_token.py", ["--frames", "128", "--envs", "4", "--eval-envs", "2"], "eval success"),
    ("compose_actor.py", ["--steps", "5"], "trainable parameters"),
    ("torchrl_ppo_loop.py", ["--frames", "128", "--envs", "4"], "done: 128 frames"),
])
def test_example_runs(script, args, expect, tiny_bfm, tmp_path):
    done = subprocess.run([sys.executable, str(EXAMPLES / script), "--bfm", str(tiny_bfm), *args],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert expect in done.stdout
