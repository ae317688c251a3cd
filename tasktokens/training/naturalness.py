"""How human-like a policy moves: the distance of its motion to the nearest motion of the clips.

The paper's "human-like" claim rests on a user study; this makes it measurable. A policy's
rollout is cut into windows of WINDOW consecutive state observations (the BFM's own 223-d state:
root height, body positions, rotations and velocities in the heading frame), standardised per
feature by the clips' statistics, and each window's distance to its nearest neighbour among the
clips' windows is taken (RMS over features). The score is the mean over the windows: 0 is a
motion the clips contain, larger is further from any of them. A nearest-neighbour distance was
chosen over an AMP-style discriminator: it needs no training (no seed, no CPU-hours, no drift
between evaluations). Validated in `benchmarks/naturalness.py`: clip playback through the
simulator scores 0 (by construction: its windows are in the reference), the tracking expert next,
random actions worst, and it separates the walking BFM from PPO's own gait; but a humanoid that
falls and lies still scores better than PPO's gait, so the score is read beside the fall rate.
"""

from __future__ import annotations

import torch

from tasktokens.envs.motion import MotionLibrary
from tasktokens.envs.observations import heading, state_observation
from tasktokens.envs.rotations import quat_to_matrix_np
from tasktokens.envs.sim import BodyState

WINDOW = 4  # steps (0.13 s at 30 Hz): a pose and how it moves
CHUNK = 1024  # query windows per distance computation


def clip_observations(motion: MotionLibrary) -> list[torch.Tensor]:
    """Per clip, its frames as state observations (frames, 223), as the env would observe them."""
    out = []
    for i in range(motion.num_clips):
        frames = int(motion.num_frames[i])
        times = torch.arange(frames, dtype=torch.double) / motion.fps
        times = times.clamp(max=float(motion.lengths[i]))
        state = motion.state(torch.full((frames,), i), times)
        rot = quat_to_matrix_np(state.body_quat.numpy())
        bodies = BodyState(pos=state.body_pos.numpy(), quat=state.body_quat.numpy(), rot=rot,
                           lin_vel=state.body_lin_vel.numpy(), ang_vel=state.body_ang_vel.numpy())
        out.append(state_observation(bodies, heading(rot)))
    return out


def windows(sequence: torch.Tensor, window: int = WINDOW) -> torch.Tensor:
    """(T, D) -> (T - window + 1, window * D): every run of `window` consecutive rows, flat."""
    if len(sequence) < window:
        return sequence.new_zeros(0, window * sequence.shape[-1])
    return sequence.unfold(0, window, 1).transpose(1, 2).reshape(len(sequence) - window + 1, -1)


class NaturalnessReference:
    """The clips' windows, standardised, and the nearest-neighbour score of other motion."""

    def __init__(self, motion: MotionLibrary | None = None, window: int = WINDOW) -> None:
        motion = motion if motion is not None else MotionLibrary()
        self.window = window
        per_clip = clip_observations(motion)
        frames = torch.cat(per_clip)
        self.mean, self.std = frames.mean(0), frames.std(0).clamp_min(1e-3)
        self.reference = torch.cat([windows(self._standardise(c), window) for c in per_clip])

    def _standardise(self, observations: torch.Tensor) -> torch.Tensor:
        return (observations - self.mean) / self.std

    def distances(self, sequences: list[torch.Tensor]) -> torch.Tensor:
        """Each window's RMS distance (over features) to its nearest reference window, for a list
        of (T, 223) observation sequences (one per episode; windows do not cross them)."""
        queries = [windows(self._standardise(s), self.window) for s in sequences]
        queries = torch.cat(queries) if queries else torch.zeros(0, self.reference.shape[1])
        nearest = [torch.cdist(chunk, self.reference).min(dim=1).values for chunk in queries.split(CHUNK)]
        return (torch.cat(nearest) if nearest else torch.zeros(0)) / self.reference.shape[1] ** 0.5

    def score(self, sequences: list[torch.Tensor]) -> float:
        """The mean nearest-neighbour distance of the sequences' windows (0: the clips' own motion)."""
        d = self.distances(sequences)
        if d.numel() == 0:
            raise ValueError(f"no window of {self.window} steps in the given sequences")
        return float(d.mean())
