"""MotionLibrary: the shipped mocap clips on our humanoid, with sampling and reference states.

At load, looping clips are unrolled (each cycle moved by the clip's per-cycle root displacement and
turn) to at least `loop_duration` seconds, every clip is mirrored left/right (doubling the set), joint
velocities come from central differences, and body positions, rotations and velocities come from
forward kinematics on our model (MuJoCo, same sensors as the env). Queries at any time interpolate
between the 30 Hz frames: linear for positions, angles and velocities, slerp for rotations.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Sequence

import mujoco
import numpy as np
import torch

from tasktokens.assets.humanoid import FOOT_GEOMS, humanoid_model
from tasktokens.envs.rotations import (
    quat_conj,
    quat_to_matrix_np,
    quat_from_yaw,
    quat_mul,
    quat_slerp,
    quat_to_rotvec,
    quat_yaw,
    rotate_z,
)
from tasktokens.envs.sim import BatchedSim

MIRROR_SUFFIX = "_mirror"
LOCOMOTION = ("walk", "turn", "run", "jog", "stand")  # name prefixes of the locomotion clips


def is_locomotion(name: str) -> bool:
    """A walk, turn, run, jog or stand clip (or a synthetic one made of them, or a mirror of one):
    what a hand-made walking prompt can describe."""
    return name.removesuffix(MIRROR_SUFFIX).startswith(LOCOMOTION)


def default_motion_dir() -> Path:
    return Path(str(resources.files("tasktokens") / "data" / "motions"))


@dataclass
class MotionState:
    """Reference frames for a batch of (clip, time) queries; body tensors are (n, bodies, ...)."""

    qpos: torch.Tensor
    qvel: torch.Tensor
    body_pos: torch.Tensor
    body_quat: torch.Tensor
    body_lin_vel: torch.Tensor
    body_ang_vel: torch.Tensor


@dataclass
class _Clip:
    name: str
    qpos: np.ndarray  # (T, nq) float64
    loop: bool
    labels: list[str]


def swap_sides(text: str) -> str:
    """The mirror image of a name or description: left <-> right."""
    return text.replace("left", "\0").replace("right", "left").replace("\0", "right")


def mirror_qpos(qpos: np.ndarray, joint_names: Sequence[str]) -> np.ndarray:
    """Reflect poses through the humanoid's sagittal plane (y -> -y), swapping left and right.

    Every body frame is world-aligned at rest, so a reflected hinge keeps its angle about y and
    negates it about x and z; the free root does the same (quaternion (w, x, y, z) -> (w, -x, y, -z)).
    """
    out = qpos.copy()
    out[:, 1] *= -1.0
    out[:, 4] *= -1.0
    out[:, 6] *= -1.0
    index = {name: i for i, name in enumerate(joint_names)}
    for i, name in enumerate(joint_names):
        partner = index[swap_sides(name)]
        sign = -1.0 if name.endswith(("_x", "_z")) else 1.0
        out[:, 7 + i] = sign * qpos[:, 7 + partner]
    return out


def unroll_loop(qpos: np.ndarray, duration: float, fps: float) -> np.ndarray:
    """Repeat one cycle (last frame = the next cycle's first) until it spans `duration` seconds.

    Each new cycle is the previous one turned about z by the cycle's heading change and moved by
    its planar root displacement, so a turning walk keeps turning and a walk keeps going.
    """
    cycle = torch.from_numpy(qpos)
    n = len(cycle) - 1
    cycles = max(1, math.ceil(duration * fps / n))
    yaw0, yaw1 = quat_yaw(cycle[0, 3:7]), quat_yaw(cycle[n, 3:7])
    dyaw = yaw1 - yaw0
    turn = quat_from_yaw(dyaw)
    parts, current = [], cycle
    for _ in range(cycles):
        parts.append(current[:n])
        nxt = current.clone()
        planar = current[:, :3] - torch.cat([cycle[0, :2], cycle.new_zeros(1)])
        nxt[:, :3] = rotate_z(planar, dyaw) + torch.cat([cycle[n, :2], cycle.new_zeros(1)])
        nxt[:, 3:7] = quat_mul(turn.expand(len(current), 4), current[:, 3:7])
        current = nxt
    parts.append(current[:1])
    return torch.cat(parts).numpy()


def finite_difference_qvel(qpos: np.ndarray, fps: float) -> np.ndarray:
    """qvel in MuJoCo's convention (root linear in world, root angular in the body frame)."""
    q = torch.from_numpy(qpos)
    dt = 1.0 / fps
    lin = torch.gradient(q[:, :3], spacing=dt, dim=0)[0]
    hinge = torch.gradient(q[:, 7:], spacing=dt, dim=0)[0]
    quat = q[:, 3:7]
    prev = torch.cat([quat[:1], quat[:-1]])
    nxt = torch.cat([quat[1:], quat[-1:]])
    span = torch.full((len(q), 1), 2 * dt, dtype=q.dtype)
    span[0] = span[-1] = dt
    ang = quat_to_rotvec(quat_mul(quat_conj(prev), nxt)) / span
    return torch.cat([lin, ang, hinge], dim=1).numpy()


def lowest_foot_point(sim: BatchedSim, ids: np.ndarray | slice = slice(None)) -> np.ndarray:
    """Height of the lowest corner of the foot boxes in simulations ids."""
    geoms = [mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in FOOT_GEOMS]
    return sim.lowest_box_corner(geoms, ids)


class MotionLibrary:
    """Clips, their text labels, sampling of (clip, time), and reference states at any time.

    Args:
        clips: clip names to load (without the mirror suffix), or None for every shipped clip.
        mirror: add the left/right mirror of every clip, named `<clip>_mirror`.
        loop_duration: looping clips are unrolled to at least this many seconds.
        path: folder with clips.npz, clips.json and labels.json (default: the shipped core set).
    """

    def __init__(self, clips: Sequence[str] | None = None, *, mirror: bool = True,
                 loop_duration: float = 10.0, path: str | Path | None = None) -> None:
        if not loop_duration > 0:
            raise ValueError(f"loop_duration must be > 0 s, got {loop_duration}")
        folder = Path(path) if path is not None else default_motion_dir()
        meta = json.loads((folder / "clips.json").read_text())
        labels = json.loads((folder / "labels.json").read_text())
        arrays = np.load(folder / "clips.npz")
        self.fps = float(meta["fps"])
        self.model = humanoid_model()
        self.joint_names = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, j)
                            for j in range(1, self.model.njnt)]
        if meta["joint_names"] != self.joint_names:
            raise ValueError(f"{folder / 'clips.json'} was converted for other joints than this humanoid's; "
                             "rerun python -m tasktokens.envs.motion_convert")
        wanted = list(meta["clips"]) if clips is None else list(clips)
        unknown = [c for c in wanted if c not in meta["clips"]]
        if unknown:
            raise ValueError(f"unknown clips {unknown}; available: {sorted(meta['clips'])}")
        loaded = []
        for name in wanted:
            qpos = arrays[name].astype(np.float64)
            loop = bool(meta["clips"][name]["loop"])
            loaded.append(_Clip(name, qpos, loop, list(labels[name])))
            if mirror:
                loaded.append(_Clip(name + MIRROR_SUFFIX, mirror_qpos(qpos, self.joint_names), loop,
                                    [swap_sides(t) for t in labels[name]]))
        self._build([
            _Clip(c.name, unroll_loop(c.qpos, loop_duration, self.fps) if c.loop else c.qpos, c.loop, c.labels)
            for c in loaded
        ])

    def _build(self, clips: list[_Clip]) -> None:
        self.names = [c.name for c in clips]
        self.labels = [c.labels for c in clips]
        self.loops = torch.tensor([c.loop for c in clips])
        self.num_frames = torch.tensor([len(c.qpos) for c in clips])
        self.lengths = (self.num_frames - 1).double() / self.fps
        self.start = torch.cat([torch.zeros(1, dtype=torch.long), self.num_frames.cumsum(0)[:-1]])
        qpos = np.concatenate([c.qpos for c in clips])
        qvel = np.concatenate([finite_difference_qvel(c.qpos, self.fps) for c in clips])
        sim = BatchedSim(self.model, len(qpos), persistent=False)
        sim.set_state(np.arange(len(qpos)), qpos, qvel)
        bodies = sim.bodies()
        self._qpos = torch.from_numpy(qpos)
        self._qvel = torch.from_numpy(qvel)
        self._body = {k: getattr(bodies, k).clone() for k in ("pos", "quat", "lin_vel", "ang_vel")}
        self._lowest = torch.from_numpy(lowest_foot_point(sim))
        self._np = {"qpos": qpos, "qvel": qvel, **{k: v.numpy() for k, v in self._body.items()}}
        self._np_start, self._np_frames = self.start.numpy(), self.num_frames.numpy()
        self._np_lengths = self.lengths.numpy()

    @property
    def num_clips(self) -> int:
        return len(self.names)

    def clip_index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no clip {name!r}; loaded: {self.names}") from None

    def sample(self, n: int, generator: torch.Generator | None = None,
               weights: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """n (clip id, time) pairs: clips by `weights` (default: by length), times uniform in each."""
        w = self.lengths.clone() if weights is None else torch.as_tensor(weights, dtype=torch.double)
        if w.shape != (self.num_clips,) or not torch.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise ValueError(f"weights must be {self.num_clips} finite, non-negative values with a positive sum")
        clip = torch.multinomial(w, n, replacement=True, generator=generator)
        times = torch.rand(n, generator=generator, dtype=torch.double) * self.lengths[clip]
        return clip, times

    def _frame_index(self, clip: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each query, the frame just before it and the blend weight toward the next: (n,), (n, 1)."""
        clip, times = np.asarray(clip, dtype=np.int64), np.asarray(times, dtype=np.float64)
        length = self._np_lengths[clip]
        if not np.isfinite(times).all() or (times < 0).any() or (times > length + 1e-9).any():
            raise ValueError("motion times must lie within [0, clip length]; see MotionLibrary.lengths")
        frame = times * self.fps
        i0 = np.minimum(np.floor(frame).astype(np.int64), self._np_frames[clip] - 2)
        return self._np_start[clip] + i0, (frame - i0)[:, None]

    def _frames(self, clip: torch.Tensor, times: torch.Tensor):
        """_frame_index as tensors: the two frames around each query and the weight, (n,), (n,), (n, 1)."""
        a, w = self._frame_index(torch.as_tensor(clip).numpy(), torch.as_tensor(times, dtype=torch.double).numpy())
        a = torch.from_numpy(a)
        return a, a + 1, torch.from_numpy(w)

    @staticmethod
    def _lerp(x: torch.Tensor, a: torch.Tensor, b: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
        w = alpha.view(-1, *([1] * (x.dim() - 1)))
        return x[a] + w * (x[b] - x[a])

    def pose(self, clip: torch.Tensor, times: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(qpos, qvel, lowest foot point height) at the queries: the cheap part of `state`."""
        return self._pose(*self._frames(clip, times))

    def _pose(self, a: torch.Tensor, b: torch.Tensor, alpha: torch.Tensor):
        qpos = self._lerp(self._qpos, a, b, alpha)
        qpos[:, 3:7] = quat_slerp(self._qpos[a, 3:7], self._qpos[b, 3:7], alpha)
        return qpos, self._lerp(self._qvel, a, b, alpha), self._lerp(self._lowest, a, b, alpha.squeeze(-1))

    def body_frames(self, clip: np.ndarray, times: np.ndarray) -> dict[str, np.ndarray]:
        """The reference bodies at the queries, as numpy arrays for per-step use: "pos", "rot"
        (rotation matrices), "lin_vel", "ang_vel" (n, bodies, ...), the hinge angles "hinges"
        (n, nq - 7) and their velocities "hinge_vel" (n, nv - 6). Rotations blend by normalised
        lerp, which differs from `state`'s slerp by less than 0.01 rad even where a body turns
        0.5 rad between two 30 Hz frames (spinkick)."""
        a, w = self._frame_index(clip, times)
        out = {}
        for key in ("pos", "lin_vel", "ang_vel"):
            x = self._np[key]
            out[key] = x[a] + w[:, None] * (x[a + 1] - x[a])
        q0, q1 = self._np["quat"][a], self._np["quat"][a + 1]
        q1 = np.where((q0 * q1).sum(-1, keepdims=True) < 0, -q1, q1)
        q = q0 + w[:, None] * (q1 - q0)
        out["rot"] = quat_to_matrix_np(q / np.linalg.norm(q, axis=-1, keepdims=True))
        hinges = self._np["qpos"][:, 7:]
        out["hinges"] = hinges[a] + w * (hinges[a + 1] - hinges[a])
        hinge_vel = self._np["qvel"][:, 6:]
        out["hinge_vel"] = hinge_vel[a] + w * (hinge_vel[a + 1] - hinge_vel[a])
        return out

    def state(self, clip: torch.Tensor, times: torch.Tensor) -> MotionState:
        """Reference state of `clip` at `times` seconds (float64), each within [0, length]."""
        a, b, alpha = self._frames(clip, times)
        qpos, qvel, _ = self._pose(a, b, alpha)
        body = {k: self._lerp(v, a, b, alpha) for k, v in self._body.items() if k != "quat"}
        return MotionState(
            qpos=qpos,
            qvel=qvel,
            body_pos=body["pos"],
            body_quat=quat_slerp(self._body["quat"][a], self._body["quat"][b], alpha.unsqueeze(-1)),
            body_lin_vel=body["lin_vel"],
            body_ang_vel=body["ang_vel"],
        )
