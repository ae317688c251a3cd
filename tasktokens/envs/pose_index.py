"""The library frame nearest a body state, up to a turn about the vertical and a shift on the ground.

Distillation's resync (`TrackingTask(resync=True)`) uses it: a rollout that drifted from its clip
goes on from the frame that matches its pose, so that the expert labels the student's own later
states against a reference it can track. A frame is described in its root's heading frame (yaw and
ground position removed): every body's position relative to the pelvis, the pelvis height, and every
body's velocity times VELOCITY_SECONDS (so that a phase of the cycle that looks alike but moves the
other way is far).

Ask matching (`TrackingTask(ask_prompts=...)`) uses it as motion matching does: among the frames
nearly as near as the nearest, the one whose next TRAVEL_SECONDS of root travel, turned onto the
body, is nearest what a prompt asks; so a walking state asked to stop, speed up or turn goes on in
the branch of the library that does that, where the library has one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tasktokens.envs.motion import MotionLibrary
from tasktokens.envs.observations import heading

VELOCITY_SECONDS = 0.1  # weight of the velocities against the positions (m per m/s)
TRAVEL_SECONDS = 1.0  # a frame's travel: its root's ground displacement over this long (held at its clip's end)


def pose_features(pos: np.ndarray, lin_vel: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """(N, features) of world-frame body positions, velocities (N, bodies, 3) and rotations
    (N, bodies, 3, 3), invariant to a turn about the vertical and a shift on the ground."""
    yaw = heading(rot)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]

    def unturned(v: np.ndarray) -> np.ndarray:
        return np.stack((c * v[..., 0] + s * v[..., 1], c * v[..., 1] - s * v[..., 0], v[..., 2]), -1)

    relative = pos - pos[:, :1] * np.array([1.0, 1.0, 0.0])  # the pelvis keeps its height
    return np.concatenate((unturned(relative).reshape(len(pos), -1),
                           VELOCITY_SECONDS * unturned(lin_vel).reshape(len(pos), -1)), -1)


@dataclass
class Match:
    """The nearest frames: their clip, time, the turn (rad) and ground shift (N, 2) that put each
    frame's pelvis on the queried one facing its way, and the feature distance."""

    clip: np.ndarray
    time: np.ndarray
    turn: np.ndarray
    shift: np.ndarray
    distance: np.ndarray


class PoseIndex:
    """Every frame of a library's clips at `dt` spacing, up to `margin` seconds before each clip's
    end (so that a matched frame still has a future to track)."""

    def __init__(self, motion: MotionLibrary, dt: float, margin: float = 0.0) -> None:
        lengths = motion.lengths.numpy()
        clips, times = [], []
        for c, length in enumerate(lengths):
            t = np.arange(0.0, max(length - margin, 0.0) + 1e-9, dt)
            clips.append(np.full(len(t), c))
            times.append(t)
        self.clip, self.time = np.concatenate(clips), np.concatenate(times)
        frames = motion.body_frames(self.clip, self.time)
        self.features = pose_features(frames["pos"], frames["lin_vel"], frames["rot"])
        self._sq_norms = (self.features ** 2).sum(-1)
        self.pelvis_xy = frames["pos"][:, 0, :2]
        self.heading = heading(frames["rot"])
        later = np.minimum(self.time + TRAVEL_SECONDS, lengths[self.clip])
        ahead = motion.body_frames(self.clip, later)["pos"][:, 0, :2]
        # Near a clip's end the displacement is over less time: scaled to TRAVEL_SECONDS' worth.
        self.travel = (ahead - self.pelvis_xy) * (TRAVEL_SECONDS / np.maximum(later - self.time, dt))[:, None]

    def __len__(self) -> int:
        return len(self.clip)

    def nearest(self, pos: np.ndarray, lin_vel: np.ndarray, rot: np.ndarray, travel: np.ndarray | None = None,
                slack: float = 0.0, clips: np.ndarray | None = None) -> Match:
        """The frame nearest each queried body state (N, bodies, ...), world frame. With `travel`
        (N, 2), the ground displacement over the next TRAVEL_SECONDS that a prompt asks (world
        frame): among the frames within `slack` of the nearest one's distance, the one that
        minimises the squared difference of its own travel (turned onto the body) from it plus its
        squared distance. `clips` (num_clips,) bool: only frames of those clips."""
        query = pose_features(pos, lin_vel, rot)
        sq = np.maximum((query ** 2).sum(-1)[:, None] - 2.0 * query @ self.features.T + self._sq_norms[None], 0.0)
        if clips is not None:
            sq = np.where(clips[self.clip][None], sq, np.inf)
        yaw = heading(rot)
        if travel is None:
            best = sq.argmin(-1)
        else:
            if not slack >= 0:
                raise ValueError(f"slack must be >= 0, got {slack}")
            near = np.sqrt(sq) <= np.sqrt(sq.min(-1, keepdims=True)) + slack
            turns = yaw[:, None] - self.heading[None]  # (N, frames)
            c, s = np.cos(turns), np.sin(turns)
            tx, ty = self.travel[:, 0][None], self.travel[:, 1][None]
            miss = (c * tx - s * ty - travel[:, :1]) ** 2 + (s * tx + c * ty - travel[:, 1:]) ** 2
            best = np.where(near, miss + sq, np.inf).argmin(-1)
        turn = yaw - self.heading[best]
        c, s = np.cos(turn), np.sin(turn)
        x, y = self.pelvis_xy[best, 0], self.pelvis_xy[best, 1]
        shift = pos[:, 0, :2] - np.stack((c * x - s * y, s * x + c * y), -1)
        distance = np.sqrt(sq[np.arange(len(best)), best])
        return Match(self.clip[best], self.time[best], turn, shift, distance)
