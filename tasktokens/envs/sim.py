"""N MuJoCo simulations of one model, stepped in C threads, with bound state and body kinematics.

Built on `mujoco.batch.Batch`, which measured faster here than `mujoco.rollout` with one call per
control step (benchmarks/RESULTS.md). Stepping ends with the position and velocity stages computed
at the new state, so body poses and the velocity sensors describe the state the policy sees, not the
state one substep earlier; in a persistent batch that costs nothing extra.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np
import torch

_VEL = mujoco.mjtStage.mjSTAGE_VEL.value
_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)


def _tracked_bodies(model: mujoco.MjModel) -> int:
    """B, checking that sensors 0..2B-1 are the linear then angular velocities of bodies 1..B."""
    lin, ang = mujoco.mjtSensor.mjSENS_FRAMELINVEL.value, mujoco.mjtSensor.mjSENS_FRAMEANGVEL.value
    count = int((model.sensor_type == lin).sum())
    expected = [(lin, b) for b in range(1, count + 1)] + [(ang, b) for b in range(1, count + 1)]
    found = [(int(model.sensor_type[i]), int(model.sensor_objid[i])) for i in range(min(2 * count, model.nsensor))]
    if count == 0 or found != expected or model.sensor_adr[2 * count - 1] != 6 * count - 3:
        raise ValueError(
            "BatchedSim needs the model's sensors to begin with a framelinvel sensor for each of "
            "bodies 1..B and then a frameangvel sensor for each (xbody frames)"
        )
    return count


@dataclass
class BodyState:
    """World-frame kinematics of tracked bodies, (..., num_bodies, 3 or 4 or 3x3).

    Torch tensors, or numpy arrays where `BatchedSim.body_arrays` says so.
    """

    pos: torch.Tensor
    quat: torch.Tensor
    rot: torch.Tensor  # rotation matrices
    lin_vel: torch.Tensor
    ang_vel: torch.Tensor


class BatchedSim:
    """The physics backend of HumanoidEnv and the MotionLibrary's forward kinematics.

    Arrays are float64 numpy views shared with MuJoCo; `bodies()` returns torch views of them.
    The model's sensors must start with a linear velocity sensor for each of bodies 1..B, then an
    angular velocity sensor for each (as tasktokens.assets.humanoid writes them): those B bodies
    are the tracked ones `bodies()` returns. Bodies a task adds after them are read from
    `xpos`/`xquat`, and sensors a task adds after them from `sensordata`.
    """

    # Simulations start their clock here, not at 0: MuJoCo's reset after an instability sets the
    # clock to 0, which `step` can then always tell from a normal step, even on an episode's first.
    CLOCK_START = 1.0

    def __init__(self, model: mujoco.MjModel, num_sims: int, nthread: int | None = None,
                 persistent: bool = True) -> None:
        self.model = model
        self.num_sims = num_sims
        self.num_bodies = _tracked_bodies(model)
        self.nthread = nthread if nthread is not None else min(torch.get_num_threads(), num_sims)
        self.batch = mujoco.batch.Batch(model, nsim=num_sims, nthread=self.nthread, persistent=persistent)
        self.qpos = self.batch.bind("qpos")
        self.qvel = self.batch.bind("qvel")
        self.ctrl = self.batch.bind("ctrl")
        self.time = self.batch.bind("time")
        # A state row is [time, qpos, qvel, ...] (mjSTATE_INTEGRATION); keep the defaults' row.
        assert np.shares_memory(self.qpos, self.batch.state) and self.batch.state.shape[1] > 1 + model.nq
        self.batch.reset()
        self._default_row = self.batch.state[0].copy()
        self._default_row[0] = self.CLOCK_START
        self.xpos = self.batch.bind("xpos")
        self.xquat = self.batch.bind("xquat")
        self.geom_xpos = self.batch.bind("geom_xpos")
        self.geom_xmat = self.batch.bind("geom_xmat")
        self.sensordata = self.batch.bind("sensordata")
        vel = self.sensordata[:, : 6 * self.num_bodies].reshape(num_sims, 2, self.num_bodies, 3)
        tracked = slice(1, 1 + self.num_bodies)
        self._arrays = BodyState(
            pos=self.xpos[:, tracked],
            quat=self.xquat[:, tracked],
            rot=self.batch.bind("xmat").reshape(num_sims, -1, 3, 3)[:, tracked],
            lin_vel=vel[:, 0],
            ang_vel=vel[:, 1],
        )
        with warnings.catch_warnings():  # derived fields are read-only arrays refreshed in place
            warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
            self._tensors = BodyState(**{k: torch.from_numpy(v) for k, v in vars(self._arrays).items()})

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Start simulations `ids` afresh at (qpos, qvel) and compute their kinematics.

        Everything else in their state (controls, warm start, the qpos/qvel columns past the
        given ones, e.g. a task's bodies) goes back to the model defaults and the clock to
        CLOCK_START, in one write of the state rows (cheaper than `Batch.reset` in a step loop).
        """
        nq, nv = qpos.shape[1], qvel.shape[1]
        rows = np.repeat(self._default_row[None], len(ids), axis=0)
        rows[:, 1 : 1 + nq] = qpos
        rows[:, 1 + self.model.nq : 1 + self.model.nq + nv] = qvel
        self.batch.state[ids] = rows
        self.forward(ids)

    def forward(self, ids: np.ndarray) -> None:
        """Recompute kinematics and sensors of simulations ids after their state was written."""
        self.batch.forward(ids, stage=_VEL)

    def step(self, nstep: int) -> np.ndarray:
        """Advance every simulation by nstep substeps; return the ids of those that failed.

        A failure is a MuJoCo error, or an instability: MuJoCo then warns and resets that
        simulation to the model defaults by itself, which shows here as a clock that did not
        advance by nstep substeps; a non-finite state counts too.
        """
        expected = self.time + nstep * self.model.opt.timestep
        try:
            self.batch.step(nstep=nstep, stage=_VEL)
            raised = np.zeros(0, dtype=np.int64)
        except mujoco.batch.SimulationError as e:
            raised = np.asarray(e.ids, dtype=np.int64)
        bad = np.abs(self.time - expected) > 1e-6
        bad |= ~np.isfinite(self.qpos).all(axis=1) | ~np.isfinite(self.qvel).all(axis=1)
        return np.union1d(raised, np.flatnonzero(bad))

    def lowest_box_corner(self, geoms: list[int], ids: np.ndarray | slice = slice(None)) -> np.ndarray:
        """Height of the lowest corner of the given box geoms, per simulation in ids."""
        pos = self.geom_xpos[ids][:, geoms]
        rot = self.geom_xmat[ids][:, geoms].reshape(len(pos), len(geoms), 3, 3)
        half = self.model.geom_size[geoms]
        corner_z = np.einsum("ngj,gcj->ngc", rot[:, :, 2, :], _CORNERS[None] * half[:, None, :])
        return (corner_z + pos[:, :, None, 2]).min(axis=(1, 2))

    def bodies(self) -> BodyState:
        """Kinematics of the tracked bodies: live, read-only torch views (float64)."""
        return self._tensors

    def body_arrays(self) -> BodyState:
        """The same as numpy views, for the env's hot path (numpy is cheaper on small arrays)."""
        return self._arrays
