import pytest
import torch

from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel, save_bfm
from tasktokens.training.ppo import PPOConfig
from tasktokens.training.task_tokens import TaskTokensConfig, train_task

TINY = BFMConfig(width=16, layers=1, heads=2, ffn=32, token_hidden=(16,), prior_hidden=(16,),
                 posterior_hidden=(32,), decoder_hidden=(32,))
SMALL = TaskTokensConfig(num_envs=4, encoder_hidden=(16,), critic_hidden=(16,), mlp_hidden=(16,),
                         ppo=PPOConfig(total_frames=128, frames_per_batch=64, minibatch=32, epochs=1))


@pytest.mark.parametrize("method", ["task_tokens", "finetune", "ppo"])
def test_every_method_trains(tmp_path, method):
    torch.manual_seed(0)
    save_bfm(BehaviorFoundationModel(TINY), tmp_path / "bfm.pt")
    out = train_task("direction", method, tmp_path / method, SMALL, bfm_path=tmp_path / "bfm.pt", progress=False)
    assert out["frames"] == 128


def test_unknown_method():
    with pytest.raises(ValueError, match="method"):
        train_task("direction", "telepathy", "unused")


def test_paper_config():
    paper = TaskTokensConfig.paper()
    assert paper.num_envs == 1024 and paper.ppo.minibatch == 4096 and paper.ppo.lr == 2e-5
