"""Synthetic clips from the real gait cycles: warps, ramps, blends, transitions, stands and arcs.

The real clips give one cycle per gait, so the state alone tells the clip and its phase. A
synthetic clip drives one or two real cycles with smooth control curves over time:

- `rate`: playback rate (1 = the clip's own pace); the root moves `rate` times as fast, so a
  warped clip's speed scales with it;
- `blend`: weight of the second gait (walk -> run at 0 -> 1), both cycles aligned on the right
  foot's strike (its farthest point ahead of the pelvis), hinge angles and root mixed at equal phase;
- `stand`: weight of the standing pose; the root stops as it rises to 1;
- `curvature`: 1/radius (1/m, left positive) added to the path's own turn.

Each curve is a list of (time s, value) knots joined by smoothsteps, so pose and velocity stay
continuous at every seam. Clips that share their first seconds (standing, a 1 m/s walk) and then
diverge (faster, slower, stop, turn either way, run) are what make a BFM listen to its prompt.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from tasktokens.envs.rotations import quat_conj, quat_from_yaw, quat_mul, quat_slerp, quat_to_rotvec, quat_yaw, rotate_z

Knots = Sequence[tuple[float, float]]
SUBSTEPS = 4  # integration steps per output frame


def curve(knots: Knots, t: np.ndarray) -> np.ndarray:
    """The control curve at times t: constant before the first knot and after the last, a
    smoothstep (zero slope at both ends) between neighbouring knots."""
    times = np.array([k[0] for k in knots], dtype=np.float64)
    values = np.array([k[1] for k in knots], dtype=np.float64)
    if len(times) == 0 or (np.diff(times) <= 0).any() or not np.isfinite(values).all():
        raise ValueError(f"a curve needs knots at increasing times with finite values, got {list(knots)}")
    t = np.asarray(t, dtype=np.float64)
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
    j = np.minimum(i + 1, len(times) - 1)
    span = np.where(j > i, times[j] - times[i], 1.0)
    u = np.clip((t - times[i]) / span, 0.0, 1.0)
    u = u * u * (3.0 - 2.0 * u)
    return values[i] + u * (values[j] - values[i])


@dataclass
class GaitCycle:
    """One cycle of a looping clip in its own heading frame, sampled at `n` phases in [0, 1).

    Phase 0 is the right foot's strike. Per phase: hinge angles, root height, the root's
    orientation relative to the cycle's heading, and the root's planar displacement and heading
    change per unit of phase (m and rad per cycle).
    """

    name: str
    period: float
    hinges: np.ndarray  # (n, nj)
    height: np.ndarray  # (n,)
    local_quat: np.ndarray  # (n, 4)
    planar_rate: np.ndarray  # (n, 2), heading frame, m per cycle
    turn: float  # rad per cycle
    lowest: np.ndarray  # (n,) lowest foot point, m

    @property
    def speed(self) -> float:
        """Mean planar root speed, m/s."""
        return float(np.linalg.norm(self.planar_rate.mean(0)) / self.period)

    def at(self, phase: np.ndarray) -> dict[str, np.ndarray]:
        """Linear interpolation (slerp for the orientation) at phases, wrapped into [0, 1)."""
        n = len(self.height)
        x = (np.asarray(phase, dtype=np.float64) % 1.0) * n
        i0 = np.floor(x).astype(np.int64) % n
        i1 = (i0 + 1) % n
        w = (x - np.floor(x))[:, None]
        lerp = lambda a: a[i0] + w.reshape(-1, *([1] * (a.ndim - 1))) * (a[i1] - a[i0])  # noqa: E731
        quat = quat_slerp(torch.from_numpy(self.local_quat[i0]), torch.from_numpy(self.local_quat[i1]),
                          torch.from_numpy(w)).numpy()
        return {"hinges": lerp(self.hinges), "height": lerp(self.height), "local_quat": quat,
                "planar_rate": lerp(self.planar_rate), "lowest": lerp(self.lowest)}


def right_foot_strikes(foot_ahead: np.ndarray) -> int:
    """The frame at which the right foot is farthest ahead of the pelvis (its strike)."""
    return int(np.argmax(foot_ahead))


def _rotvec_to_quat(rotvec: torch.Tensor) -> torch.Tensor:
    angle = rotvec.norm(dim=-1, keepdim=True)
    axis = rotvec / angle.clamp_min(1e-12)
    return torch.cat([torch.cos(angle / 2), axis * torch.sin(angle / 2)], dim=-1)


def close_loop(hinges: torch.Tensor, height: torch.Tensor, local: torch.Tensor):
    """Make a recorded cycle (T + 1 frames) periodic: the mocap's last frame differs from its first
    (by up to 0.46 rad on a hinge of the walk), which would pop once per cycle; the difference is
    spread linearly over the cycle instead (for the orientation, as a rotation)."""
    n = len(hinges) - 1
    ramp = (torch.arange(n + 1, dtype=hinges.dtype) / n).unsqueeze(-1)
    hinges = hinges - ramp * (hinges[n] - hinges[0])
    height = height - ramp[:, 0] * (height[n] - height[0])
    gap = quat_to_rotvec(quat_mul(local[n], quat_conj(local[0])))
    local = quat_mul(_rotvec_to_quat(-ramp * gap), local)
    return hinges, height, local


def extract_cycle(name: str, qpos: np.ndarray, fps: float, foot_ahead: np.ndarray, lowest: np.ndarray) -> GaitCycle:
    """The GaitCycle of a looping clip stored as one cycle whose last frame is the next cycle's first.

    The cycle's frame is its smooth heading turned so that the mean travel points along +x (the
    pelvis's own yaw sways by several degrees within a stride), and the loop is closed.

    Args:
        qpos: (T + 1, nq) the cycle; foot_ahead: (T + 1,) the right foot's forward distance from
            the pelvis in the root's heading frame; lowest: (T + 1,) lowest foot point.
    """
    q = torch.from_numpy(np.asarray(qpos, dtype=np.float64))
    n = len(q) - 1
    if n < 4:
        raise ValueError(f"{name}: a cycle needs at least 5 frames, got {len(q)}")
    yaw = quat_yaw(q[:, 3:7])
    turn = float(torch.atan2(torch.sin(yaw[n] - yaw[0]), torch.cos(yaw[n] - yaw[0])))
    heading = yaw[0] + turn * torch.arange(n + 1, dtype=q.dtype) / n  # the cycle's smooth heading
    step = torch.cat([q[1:, :2] - q[:-1, :2], q.new_zeros(n, 1)], dim=1)
    mid_heading = heading[:-1] + 0.5 * turn / n
    rate = rotate_z(step, -mid_heading)[:, :2] * n  # m per cycle, between frames i and i + 1
    travel = torch.atan2(rate[:, 1].mean(), rate[:, 0].mean())  # the mean travel in that frame
    heading, mid_heading = heading + travel, mid_heading + travel
    rate = rotate_z(step, -mid_heading)[:, :2] * n
    local = quat_mul(quat_conj(quat_from_yaw(heading)), q[:, 3:7])
    hinges, height, local = close_loop(q[:, 7:], q[:, 2], local)
    s = right_foot_strikes(np.asarray(foot_ahead[:n]))
    order = (np.arange(n) + s) % n
    # rate[i] lies between frames i and i+1: shift it half a frame onto frame i by averaging
    rate_frames = 0.5 * (rate + torch.roll(rate, 1, dims=0))
    return GaitCycle(
        name=name, period=n / fps, hinges=hinges[:n].numpy()[order], height=height[:n].numpy()[order],
        local_quat=local[:n].numpy()[order], planar_rate=rate_frames.numpy()[order], turn=turn,
        lowest=np.asarray(lowest[:n], dtype=np.float64)[order],
    )


@dataclass
class Recipe:
    """How a synthetic clip is made: its gaits and control curves (see the module docstring)."""

    name: str
    gaits: tuple[str, ...]  # one or two cycle names
    duration: float
    labels: tuple[str, ...]
    rate: Knots = ((0.0, 1.0),)
    blend: Knots = ((0.0, 0.0),)
    stand: Knots = ((0.0, 0.0),)
    curvature: Knots = ((0.0, 0.0),)
    start_phase: float | None = 0.0  # None: the first gait's mid-stance, which the builder finds

    def to_json(self) -> dict:
        return {"gaits": list(self.gaits), "duration": self.duration, "rate": [list(k) for k in self.rate],
                "blend": [list(k) for k in self.blend], "stand": [list(k) for k in self.stand],
                "curvature": [list(k) for k in self.curvature],
                "start_phase": "mid-stance" if self.start_phase is None else self.start_phase}


@dataclass
class StandPose:
    """The idle pose: hinge angles, root height and root orientation (heading frame)."""

    hinges: np.ndarray
    height: float
    local_quat: np.ndarray
    lowest: float = 0.0


def synthesize(recipe: Recipe, cycles: dict[str, GaitCycle], stand: StandPose,
               fps: float) -> tuple[np.ndarray, np.ndarray]:
    """qpos (T, nq) at `fps` for the recipe, starting at the origin heading +x, and (T,) the
    lowest foot point its gaits had at each frame (blended like the pose): the builder moves each
    frame's root height so that its own lowest foot point matches it (stance on the floor, flight
    kept), which needs forward kinematics.
    """
    if recipe.start_phase is None:
        raise ValueError(f"{recipe.name}: start_phase None (mid-stance) needs the body model: build it with motion_build")
    if not recipe.duration > 0:
        raise ValueError(f"{recipe.name}: duration must be > 0 s, got {recipe.duration}")
    missing = [g for g in recipe.gaits if g not in cycles]
    if missing or not 1 <= len(recipe.gaits) <= 2:
        raise ValueError(f"{recipe.name}: needs one or two gaits of {sorted(cycles)}, got {recipe.gaits}")
    a = cycles[recipe.gaits[0]]
    b = cycles[recipe.gaits[-1]]
    frames = int(round(recipe.duration * fps)) + 1
    dt = 1.0 / (fps * SUBSTEPS)
    t = np.arange((frames - 1) * SUBSTEPS + 1) * dt
    rate, blend = curve(recipe.rate, t), curve(recipe.blend, t)
    still, kappa = curve(recipe.stand, t), curve(recipe.curvature, t)
    if (rate < 0).any() or (blend < 0).any() or (blend > 1).any() or (still < 0).any() or (still > 1).any():
        raise ValueError(f"{recipe.name}: rate must be >= 0, blend and stand within [0, 1]")
    period = (1 - blend) * a.period + blend * b.period
    dphase = rate / period * dt
    phase = recipe.start_phase + np.concatenate([[0.0], np.cumsum(dphase[:-1])])
    ga, gb = a.at(phase), b.at(phase)
    mix = lambda key: (1 - blend.reshape(-1, *([1] * (ga[key].ndim - 1)))) * ga[key] + \
        blend.reshape(-1, *([1] * (ga[key].ndim - 1))) * gb[key]  # noqa: E731
    move = 1.0 - still
    planar = mix("planar_rate") * (dphase * move)[:, None]  # m per integration step, heading frame
    turn_rate = ((1 - blend) * a.turn + blend * b.turn) * dphase * move
    heading = np.concatenate([[0.0], np.cumsum(turn_rate[:-1] + kappa[:-1] * np.linalg.norm(planar[:-1], axis=1))])
    step = rotate_z(torch.from_numpy(np.concatenate([planar, np.zeros((len(t), 1))], axis=1)),
                    torch.from_numpy(heading)).numpy()[:, :2]
    xy = np.concatenate([[[0.0, 0.0]], np.cumsum(step[:-1], axis=0)])
    keep = slice(None, None, SUBSTEPS)
    w = still[keep][:, None]
    hinges = (1 - w) * mix("hinges")[keep] + w * stand.hinges[None]
    height = (1 - w[:, 0]) * mix("height")[keep] + w[:, 0] * stand.height
    gait_quat = quat_slerp(torch.from_numpy(ga["local_quat"][keep]), torch.from_numpy(gb["local_quat"][keep]),
                           torch.from_numpy(blend[keep][:, None]))
    local = quat_slerp(gait_quat, torch.from_numpy(np.repeat(stand.local_quat[None], frames, axis=0)),
                       torch.from_numpy(w))
    root_quat = quat_mul(quat_from_yaw(torch.from_numpy(heading[keep])), local).numpy()
    lowest = (1 - w[:, 0]) * mix("lowest")[keep] + w[:, 0] * stand.lowest
    qpos = np.concatenate([xy[keep], height[:, None], root_quat, hinges], axis=1)
    return qpos, lowest
