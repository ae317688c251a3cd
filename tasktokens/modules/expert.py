"""The full-body tracking expert of BFM pretraining (stage 1): an MLP residual on reference tracking.

The expert sees the state, the full-body future reference (("task", "goal")) and the action that
PD-tracks the next reference frame with velocity feed-forward (("task", "ref_action")); its mean is
that action plus an MLP correction, and its exploration noise a learned state-independent log-std,
starting at the BFM's fixed -2.9 (with -1.6, episodes grew from 7 to 12 steps in 1M frames; with
-2.9, from 8 to 15 in 61k frames: the noise of a hinge triplet's action scale, ~pi, made every
episode fall), or held fixed (`fixed_log_std`). Learned, it narrows (-3.54 in the v2 walk expert
after 2.9M frames) and the expert no longer survives the noise its students are rolled out under
(under exp(-2.9) it falls in every walk clip within 100 steps): an expert that is to label noisy
states trains under that noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torch import nn
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator

from tasktokens import keys
from tasktokens.checkpoints import check_actuation, load_checkpoint
from tasktokens.envs.tasks.tracking import CLIP, REF_ACTION
from tasktokens.modules.normalized_mlp import NormalizedMLP
from tasktokens.modules.normalizer import RunningNorm
from tasktokens.modules.tokenizers import mlp

EXPERT_INPUTS = [keys.OBSERVATION, keys.TASK_GOAL]


class ResidualGaussian(nn.Module):
    """(observation, goal, reference action) -> (loc, scale)."""

    def __init__(self, in_size: int, action_size: int, hidden: Sequence[int], init_log_std: float,
                 learn_std: bool = True) -> None:
        super().__init__()
        self.norm = RunningNorm(in_size)
        self.net = mlp([in_size, *hidden, action_size])
        nn.init.zeros_(self.net[-1].weight)  # start on the reference pose
        nn.init.zeros_(self.net[-1].bias)
        log_std = torch.full((action_size,), init_log_std)
        if learn_std:
            self.log_std = nn.Parameter(log_std)
        else:  # a buffer under the same state_dict key: checkpoints load either way
            self.register_buffer("log_std", log_std)

    def forward(self, observation: torch.Tensor, goal: torch.Tensor, ref_action: torch.Tensor):
        loc = ref_action + self.net(self.norm(torch.cat((observation, goal), dim=-1)))
        return loc, self.log_std.exp().expand_as(loc)


def _input_size(env) -> int:
    spec = env.observation_spec
    return spec[keys.OBSERVATION].shape[-1] + spec[keys.TASK_GOAL].shape[-1]


def make_tracking_expert(env, hidden: Sequence[int] = (512, 256), init_log_std: float = -2.9,
                         fixed_log_std: float | None = None) -> ProbabilisticActor:
    """The expert policy for a tracking env; writes action, action_log_prob, loc, scale. Its
    log-std is learned from `init_log_std`, or held at `fixed_log_std` when that is given."""
    action_size = env.action_spec.shape[-1]
    learn = fixed_log_std is None
    gaussian = ResidualGaussian(_input_size(env), action_size, hidden, init_log_std if learn else fixed_log_std,
                                learn_std=learn)
    module = TensorDictModule(gaussian, in_keys=[*EXPERT_INPUTS, REF_ACTION], out_keys=[keys.LOC, keys.SCALE])
    return ProbabilisticActor(module, in_keys=[keys.LOC, keys.SCALE], distribution_class=IndependentNormal,
                              spec=env.full_action_spec_unbatched, return_log_prob=True)


def make_tracking_critic(env, hidden: Sequence[int] = (512, 256)) -> ValueOperator:
    return ValueOperator(NormalizedMLP(_input_size(env), hidden), in_keys=EXPERT_INPUTS)


def hold_log_std(expert: ProbabilisticActor, log_std: float) -> None:
    """Set a fixed-sigma expert's log-std (after a warm start loaded another expert's)."""
    (gaussian,) = [m for m in expert.modules() if isinstance(m, ResidualGaussian)]
    if isinstance(gaussian.log_std, nn.Parameter):
        raise ValueError("this expert learns its log-std: build it with make_tracking_expert(fixed_log_std=...)")
    gaussian.log_std.fill_(log_std)


DEFAULT_HIDDEN = (512, 256)  # the expert's layers where a checkpoint does not record them (the shipped ones)


def load_tracking_expert(checkpoint: str | Path | dict, env,
                         hidden: Sequence[int] | None = None) -> ProbabilisticActor:
    """The expert of a stage-1 checkpoint (`tasktokens pretrain-expert`: its path, or the record
    already read from it), in eval mode, with the hidden layers the checkpoint records (`hidden`
    for one that does not). An env of another actuation than the expert's is refused."""
    source = "the expert checkpoint" if isinstance(checkpoint, dict) else checkpoint
    if not isinstance(checkpoint, dict):
        checkpoint = load_checkpoint(checkpoint)
    check_actuation(checkpoint, env, source)
    recorded = (checkpoint.get("metadata") or {}).get("expert_hidden")
    expert = make_tracking_expert(env, tuple(recorded or hidden or DEFAULT_HIDDEN))
    expert.load_state_dict(checkpoint["actor"])
    return expert.eval()


class ExpertPerClip(TensorDictModuleBase):
    """Several tracking experts as one labeller: each env's "loc" comes from the expert assigned to
    the clip its episode tracks (("task", "clip")). Distillation can then take a clip's labels from
    a specialist trained on that clip alone (a run-only expert tracks the run clips after 2.6M
    frames; the all-clip expert had not in 7M).

    Args:
        experts: tracking experts (TensorDictModules writing "loc").
        assignment: (num_clips,) index into `experts` for each clip of the env's MotionLibrary.
    """

    def __init__(self, experts: Sequence[TensorDictModuleBase], assignment: torch.Tensor) -> None:
        super().__init__()
        assignment = torch.as_tensor(assignment, dtype=torch.long)
        if assignment.dim() != 1 or assignment.min() < 0 or assignment.max() >= len(experts):
            raise ValueError(f"assignment must give each clip an index in [0, {len(experts)}), got {assignment}")
        self.experts = nn.ModuleList(experts)
        self.register_buffer("assignment", assignment)
        self.in_keys = list(dict.fromkeys([k for e in experts for k in e.in_keys] + [CLIP]))
        self.out_keys = [keys.LOC]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        chosen = self.assignment[tensordict.get(CLIP).reshape(-1)]
        locs = torch.stack([e(tensordict.clone()).get(keys.LOC) for e in self.experts])  # (experts, N, actions)
        return tensordict.set(keys.LOC, locs[chosen, torch.arange(len(chosen))])


def make_labeller(env, expert: str | Path | dict, specialists: Sequence[tuple[Sequence[str], str | Path]] = (),
                  hidden: Sequence[int] | None = None) -> TensorDictModuleBase:
    """Distillation's labeller on a tracking env: the all-clip expert, or with specialists (each a
    list of clip names and a stage-1 checkpoint, loaded once) an ExpertPerClip that labels those
    clips and their mirrors by their specialist. A clip the env's MotionLibrary lacks is refused."""
    from tasktokens.envs.motion import MIRROR_SUFFIX

    names = env.base_env.task.motion.names
    for clips, _ in specialists:
        unknown = [c for c in clips if c not in names]
        if unknown or not clips:
            raise ValueError(f"--specialist takes clips of {names}, got {list(clips)}")
    base = load_tracking_expert(expert, env, hidden)
    if not specialists:
        return base
    assignment = torch.zeros(len(names), dtype=torch.long)
    for i, (clips, _) in enumerate(specialists, start=1):
        for clip in clips:
            for name in (clip, clip + MIRROR_SUFFIX):
                if name in names:
                    assignment[names.index(name)] = i
    experts = [base, *(load_tracking_expert(path, env, hidden) for _, path in specialists)]
    return ExpertPerClip(experts, assignment)

