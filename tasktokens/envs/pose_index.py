"""The library frame nearest a body state, up to a turn about the vertical and a shift on the ground.

Distillation's resync (`TrackingTask(resync=True)`) uses it: a rollout that drifted from its clip
goes on from the frame that matches its pose, so that the expert labels the student's own later
states against a reference it can track. A frame is described in its root's heading frame (yaw and
ground position removed): every body's position relative to the pelvis, the pelvis height, and every
body's velocity times VELOCITY_SECONDS (so that a phase of the cycle that looks alike but moves the
other way is far).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tasktokens.envs.motion import MotionLibrary
from tasktokens.envs.observations import heading

VELOCITY_SECONDS = 0.1  # weight of the velocities against the positions (m per m/s)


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

    def __len__(self) -> int:
        return len(self.clip)

    def nearest(self, pos: np.ndarray, lin_vel: np.ndarray, rot: np.ndarray) -> Match:
        """The frame nearest each queried body state (N, bodies, ...), world frame."""
        query = pose_features(pos, lin_vel, rot)
        sq = (query ** 2).sum(-1)[:, None] - 2.0 * query @ self.features.T + self._sq_norms[None]
        best = sq.argmin(-1)
        turn = heading(rot) - self.heading[best]
        c, s = np.cos(turn), np.sin(turn)
        x, y = self.pelvis_xy[best, 0], self.pelvis_xy[best, 1]
        shift = pos[:, 0, :2] - np.stack((c * x - s * y, s * x + c * y), -1)
        distance = np.sqrt(np.maximum(sq[np.arange(len(best)), best], 0.0))
        return Match(self.clip[best], self.time[best], turn, shift, distance)
