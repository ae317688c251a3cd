"""Is multi-modal prompting kept? With a trained task token in place, a text prompt should still
change what the humanoid does (the BFM is frozen), while a fine-tuned BFM no longer responds.

`prompt_response` runs a policy of a task's evaluation env with one text prompt written into the
BFM's text slot (visible) at every step, and measures what it does: the root's mean planar speed
and its mean yaw rate over the episode's steps, and the share of envs that fell. The spread of the
speeds across prompts is the prompt's measured effect.
"""

from __future__ import annotations

import numpy as np
import torch

from tasktokens import keys
from tasktokens.envs.observations import heading
from tasktokens.envs.priors import TEXT, TEXT_MASK
from tasktokens.envs.tasks.common import wrap_angle
from tasktokens.envs.text import embed

PROMPTS = ("a person stands still", "a person walks slowly", "a person walks forward", "a person runs forward",
           "a person walks and turns left")


def with_prompt(policy, prompt: str):
    """`policy` with `prompt`'s embedding shown in the text slot of every state it acts on."""
    embedding = embed([prompt])[0]

    def act(td):
        n = td.batch_size[0]
        td.set(TEXT, embedding.to(td.device).expand(n, -1).clone())
        td.set(TEXT_MASK, torch.ones(n, 1, dtype=torch.bool, device=td.device))
        return policy(td)

    return act


@torch.no_grad()
def prompt_response(policy, env, prompt: str, steps: int) -> dict[str, float]:
    """Mean planar speed (m/s) and |yaw rate| (rad/s) over `steps` of `env` (an eval env with
    prior inputs) under `prompt`, and the share of envs that fell."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    if TEXT not in env.observation_spec.keys(include_nested=True):
        raise ValueError("prompting needs an env with prior inputs (priors 'jc', 'text' or 'jc+text')")
    act = with_prompt(policy, prompt)
    base, td = env.base_env, env.reset()
    speeds, turns, fell = [], [], np.zeros(base.num_envs, dtype=bool)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(steps):
            before = base.sim.body_arrays().pos[:, 0, :2].copy()
            yaw = heading(base.sim.body_arrays().rot)
            out, td = env.step_and_maybe_reset(act(td))
            after = base.sim.body_arrays()
            speeds.append(np.linalg.norm(after.pos[:, 0, :2] - before, axis=-1) / base.control_dt)
            turns.append(np.abs(wrap_angle(heading(after.rot) - yaw)) / base.control_dt)
            fell |= out["next", keys.FALLEN].squeeze(-1).cpu().numpy()
    return {"speed": float(np.mean(speeds)), "yaw_rate": float(np.mean(turns)), "fell": float(fell.mean())}
