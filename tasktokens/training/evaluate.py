"""Evaluation of tracking policies (the expert, the BFM) on every clip, and zero-shot text prompting.

Each clip is played from its start for its length (300 steps at most, so 10 s for looping clips),
one env per clip. A clip succeeds when no body gets farther than 0.5 m from its reference over the
whole clip; the figures per clip are success, mean body-position error (cm) and episode length.
BFM policies are evaluated under three conditionings, all from the clip's own future: full (every
conditionable body and the root entry in every near-future token), sparse (pelvis, head and hands
only) and pelvis_t+10 (the pelvis and the root velocity in the t+10 token alone: the pattern of
Direction's J.C. prior, sparse in time as well). They act on the prior's latent, as inference does,
or on the posterior's mean, which sees the clip's whole unmasked future as distillation's rollouts
do: where the posterior tracks a clip and the prior does not, the prior has not learnt that prompt.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from tensordict import TensorDictBase

from tasktokens import keys
from tasktokens.envs import MotionLibrary, make_env
from tasktokens.envs.motion import is_locomotion
from tasktokens.envs.priors import CONDITIONABLE_BODIES, ENTRIES, NEAR_STEPS, NUM_TARGETS, TEXT, TEXT_MASK
from tasktokens.envs.tasks import TrackingTask
from tasktokens.modules.bfm import bfm_inputs
from tasktokens.names import DEFAULT_ACTUATION
from tasktokens.training import one_torch_thread
from tasktokens.training.distill import student_mean, unmasked_future
from tasktokens.training.masking import show_targets

SUCCESS_DRIFT = 0.5
MAX_STEPS = 300


def _conditioning(bodies: tuple[str, ...], root_slots: tuple[bool, bool], tokens: range) -> tuple[torch.Tensor, range]:
    """(slots (ENTRIES, 2): both slots of `bodies`, the root entry's velocity/heading slots as
    given; the near tokens shown)."""
    slots = torch.zeros(ENTRIES, 2, dtype=torch.bool)
    slots[[CONDITIONABLE_BODIES.index(b) for b in bodies]] = True
    slots[ENTRIES - 1] = torch.tensor(root_slots)
    return slots, tokens


CONDITIONING = {
    "full": _conditioning(CONDITIONABLE_BODIES, (True, True), range(NEAR_STEPS)),
    "sparse": _conditioning(("pelvis", "head", "right_hand", "left_hand"), (False, False), range(NEAR_STEPS)),
    "pelvis_t+10": _conditioning(("pelvis",), (True, False), range(NEAR_STEPS - 1, NEAR_STEPS)),
}
LATENTS = ("prior", "posterior")
Policy = Callable[[TensorDictBase], torch.Tensor]


def bfm_policy(bfm, conditioning: str, latent: str = "prior") -> Policy:
    """The BFM's mean action with only the `conditioning` entries and near-future tokens shown, on
    the prior's latent or on the posterior's mean (`latent`)."""
    if conditioning not in CONDITIONING:
        raise ValueError(f"conditioning must be one of {sorted(CONDITIONING)}, got {conditioning!r}")
    if latent not in LATENTS:
        raise ValueError(f"latent must be one of {LATENTS}, got {latent!r}")
    entries, tokens = CONDITIONING[conditioning]

    def act(td: TensorDictBase) -> torch.Tensor:
        shown = td.clone()
        n = shown.batch_size[0]
        near = torch.zeros(n, NUM_TARGETS, dtype=torch.bool)
        near[:, tokens] = True
        show_targets(shown, entries.expand(n, -1, -1), near)
        shown.set(TEXT_MASK, torch.zeros(n, 1, dtype=torch.bool))
        with torch.no_grad():
            noise = torch.zeros(n, bfm.config.latent)
            return student_mean(bfm, bfm_inputs(shown), unmasked_future(td), noise, latent)

    return act


def expert_policy(expert) -> Policy:
    """The expert's mean action; eval mode, so its observation normaliser stays as trained."""
    expert.eval()

    def act(td: TensorDictBase) -> torch.Tensor:
        with torch.no_grad():
            return expert(td.clone()).get(keys.LOC)

    return act


def evaluate_tracking(policy: Policy, motion: MotionLibrary | None = None, max_steps: int = MAX_STEPS,
                      resync: bool = False, actuation: str = DEFAULT_ACTUATION) -> list[dict]:
    """One episode per clip from its start; per clip: success, mean error (cm), steps, length.
    With `resync` a drifted episode goes on from the library frame nearest its pose (as in
    distillation's rollouts) and success is only that it never ended on a fall or on leaving the
    library's poses: a policy that stays up and carries on, not one that keeps to its clip.
    `actuation` is the one the policy was trained on (its checkpoint's)."""
    motion = motion if motion is not None else MotionLibrary()
    n = motion.num_clips
    task = TrackingTask(motion, drift=SUCCESS_DRIFT, resync=resync)
    env = make_env(task, n, seed=0, priors="jc", motion=motion, max_episode_steps=max_steps,
                   terminate_on_fall=False, actuation=actuation)
    task.schedule = (np.arange(n), np.zeros(n))
    target_steps = np.minimum(np.floor(motion.lengths.numpy() * motion.fps).astype(int) - 1, max_steps)
    td = env.reset()
    errors = [[] for _ in range(n)]
    steps = np.zeros(n, dtype=int)
    finished = np.zeros(n, dtype=bool)
    survived = np.zeros(n, dtype=bool)
    for _ in range(max_steps):
        with one_torch_thread():
            action = policy(td).clamp(-1.0, 1.0)
        data, td = env.step_and_maybe_reset(td.set(keys.ACTION, action))
        nxt = data["next"]
        error = nxt[keys.TASK_ERROR].squeeze(-1).numpy()
        done = nxt[keys.DONE].squeeze(-1).numpy()
        active = ~finished
        for i in np.flatnonzero(active):
            errors[i].append(error[i])
        steps[active] += 1
        ended = active & done
        survived[ended] = ~nxt[keys.TERMINATED].squeeze(-1).numpy()[ended]
        finished |= ended
        if finished.all():
            break
    return [
        {"clip": motion.names[i], "success": bool(survived[i] and (resync or steps[i] >= target_steps[i])),
         "mean_error_cm": 100 * float(np.mean(errors[i])), "steps": int(steps[i]), "clip_steps": int(target_steps[i]),
         "resyncs": int(task.resyncs[i])}
        for i in range(n)
    ]


def summary(results: list[dict]) -> dict:
    """Success rates overall and on the locomotion clips (envs.motion.is_locomotion)."""
    def rate(rows):
        return float(np.mean([r["success"] for r in rows])) if rows else float("nan")

    locomotion = [r for r in results if is_locomotion(r["clip"])]
    good = [r["mean_error_cm"] for r in results if r["success"]]
    return {"success": rate(results), "locomotion_success": rate(locomotion),
            "mean_error_cm_where_success": float(np.mean(good)) if good else float("nan")}


def zero_shot_walk(bfm, steps: int = MAX_STEPS, num_envs: int = 16) -> float:
    """Forward root speed (m/s, along each episode's start heading) with only the text
    "a person walks forward" shown: no joint targets."""
    from tasktokens.envs.text import WALK_FORWARD, embed

    env = make_env("upright", num_envs, seed=0, priors="text", terminate_on_fall=False, max_episode_steps=steps + 1,
                   actuation=bfm.actuation)
    td = env.reset()
    text = embed([WALK_FORWARD]).expand(num_envs, -1)
    base = env.base_env
    start = base.sim.body_arrays().pos[:, 0, :2].copy()
    yaw = np.arctan2(base.sim.body_arrays().rot[:, 0, 1, 0], base.sim.body_arrays().rot[:, 0, 0, 0])
    for _ in range(steps):
        td.set(TEXT, text)
        with torch.no_grad():
            action = bfm(**bfm_inputs(td))
        _, td = env.step_and_maybe_reset(td.set(keys.ACTION, action.clamp(-1.0, 1.0)))
    moved = base.sim.body_arrays().pos[:, 0, :2] - start
    forward = moved[:, 0] * np.cos(yaw) + moved[:, 1] * np.sin(yaw)
    return float(forward.mean() / (steps * base.control_dt))
