"""Compose a Task Tokens actor by hand, with an extra text prior the env does not emit.

The pieces are plain TensorDictModules: a module that writes a prompt's sentence embedding into the
BFM's text slot, the trainable TaskEncoder, and the frozen BFM as the policy head, chained and wrapped
in a torchrl ProbabilisticActor with the BFM's fixed sigma.

    python examples/compose_actor.py --prompt "a person walks forward"
"""

import argparse

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import IndependentNormal, ProbabilisticActor

from tasktokens import keys
from tasktokens.envs import make_env
from tasktokens.envs.priors import TEXT, TEXT_MASK
from tasktokens.envs.tasks.common import TASK_BODY_POS
from tasktokens.envs.text import embed
from tasktokens.modules import TaskEncoder, load_bfm
from tasktokens.modules.actors import BFMPolicyHead
from tasktokens.modules.bfm import BFM_INPUTS

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--prompt", default="a person walks forward",
                    help="a shipped prompt (`tasktokens prompts` lists them; any other needs the [text] extra)")
parser.add_argument("--bfm", default=None, help="a BFM checkpoint (default: the shipped one)")
parser.add_argument("--steps", type=int, default=30, help="control steps to run the composed actor for")
args = parser.parse_args()


class Prompt(nn.Module):
    """Writes one fixed prompt's embedding, visible, for every env in the batch."""

    def __init__(self, prompt: str) -> None:
        super().__init__()
        self.register_buffer("embedding", embed([prompt])[0])  # ValueError for a prompt it cannot embed

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n = observation.shape[0]
        return self.embedding.expand(n, -1), torch.ones(n, 1, dtype=torch.bool)


try:
    prompt = Prompt(args.prompt)
except ValueError as e:
    parser.error(str(e))
bfm = load_bfm(args.bfm)
env = make_env("direction", 8, seed=0, priors="jc", actuation=bfm.actuation)  # J.C. targets from the env, text from us
goal_size = env.observation_spec[keys.TASK_GOAL].shape[-1]
graph = TensorDictSequential(
    TensorDictModule(prompt, in_keys=[keys.OBSERVATION], out_keys=[TEXT, TEXT_MASK]),
    TensorDictModule(TaskEncoder(goal_size, bfm.config.width, hidden=(256, 256)),
                     in_keys=[keys.TASK_GOAL, TASK_BODY_POS], out_keys=[("tokens", "task")]),
    TensorDictModule(BFMPolicyHead(bfm), in_keys={**BFM_INPUTS, "task_tokens": ("tokens", "task")},
                     out_keys=["loc", "scale"]),  # the head's keyword arguments -> the keys they read
    selected_out_keys=["loc", "scale"],
)
actor = ProbabilisticActor(graph, in_keys=["loc", "scale"], distribution_class=IndependentNormal,
                           spec=env.full_action_spec_unbatched, return_log_prob=True)
trainable = sum(p.numel() for p in actor.parameters() if p.requires_grad)
print(f"trainable parameters: {trainable:,} (the task encoder); BFM frozen: {bfm.frozen}")
with set_exploration_type(ExplorationType.DETERMINISTIC):
    rollout = env.rollout(args.steps, actor, break_when_any_done=False)
print(f"{args.steps} steps with the prompt {args.prompt!r}: mean reward {rollout['next', 'reward'].mean():.3f}")
