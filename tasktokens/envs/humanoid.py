"""HumanoidEnv: N MuJoCo humanoids in one torchrl EnvBase, stepped in C threads.

30 Hz control over 120 Hz physics (4 substeps). Actions in [-1, 1] per hinge become PD targets
(offset + scale * a) of position actuators. Resets are partial (only the envs marked in "_reset"),
to a standing pose or to a MotionLibrary frame (reference-state init). Every step says whether
the humanoid has fallen (`fallen`); falls end training episodes, and with `success_termination`
a terminal success (Strike's box down) ends the episode.

Faults never crash the env and never produce NaN observations:

* an action with a non-finite entry is replaced, for that env, by the zero action (PD targets at
  the offsets) and flagged in `invalid_action`; finite actions are clipped to the action spec's
  [-1, 1] (policy samples of a Gaussian exceed it a little), as torchrl's own envs expect;
* an action of the wrong shape raises ValueError;
* a simulation that goes unstable (MuJoCo warns and resets it) or turns non-finite is put back
  at the standing pose, gets reward 0, terminates, and is flagged in `invalid_physics`.
"""

from __future__ import annotations

import functools
import math
import numbers

import mujoco
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from tasktokens import keys
from tasktokens.assets.humanoid import (
    FOOT_BODIES,
    FRAME_SKIP,
    action_offset_scale,
    get_actuation,
    humanoid_spec,
)
from tasktokens.envs.motion import MotionLibrary
from tasktokens.names import DEFAULT_ACTUATION
from tasktokens.envs.observations import heading, observation_size, state_observation
from tasktokens.envs.physics import PhysicsParams
from tasktokens.envs.priors import PRIOR_MODES, Priors, prior_spec
from tasktokens.envs.rotations import quat_from_yaw, quat_mul, quat_yaw, rotate_z
from tasktokens.envs.sim import BatchedSim
from tasktokens.envs.tasks.base import StepContext, Task
from tasktokens.envs.tasks.upright import UprightTask

RESET_MODES = ("stand", "motion")


MAX_STATE = 1e6  # |qpos| and |qvel| entries beyond it are an exploded state


def _on_cpu(method):
    """Run an env method with CPU as torch's default device: the simulation and the tensors built
    from it live on the CPU whatever default device the caller set; `_output` hands them over to
    the env's device. The device context is entered only when another default is set: as a torch
    function mode it intercepts every op, a fifth of a J.C. env's step."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        if torch.get_default_device().type == "cpu":
            return method(self, *args, **kwargs)
        with torch.device("cpu"):
            return method(self, *args, **kwargs)

    return wrapper


def _whole(value, name: str) -> int:
    """A count argument as an int: any integral type (numpy's too), >= 1."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be a positive whole number, got {value!r}")
    return int(value)


class HumanoidEnv(EnvBase):
    """Batched humanoid env; the task object adds goal, reward and termination.

    Args:
        task: the Task (default: UprightTask, which rewards staying upright).
        num_envs: number of simulations; the env's batch_size is [num_envs].
        reset_mode: "stand" (the model's standing pose) or "motion" (a frame of `motion`).
        motion: the MotionLibrary for "motion" resets (default: the shipped core set's clips the
            task starts from, `task.start_clips`: walks and turns for the paper's tasks).
        random_heading: turn every reset pose by a uniform random yaw (unless the task wants
            its episodes to start facing +x).
        frame_skip: physics substeps per control step (4: 30 Hz control at 120 Hz physics).
        fall_height: a body other than the feet below this height (m) is a fall.
        terminate_on_fall: falls end the episode (training); evaluation keeps going, so that a
            fall fails the task's success windows instead.
        success_termination: a task whose success is a terminal event (Strike's box down) ends the
            episode there, as the paper's evaluation does; training keeps going, so that the policy
            also learns what follows.
        max_episode_steps: episodes are truncated after this many control steps (None: never).
        priors: the prior tokens' raw inputs to emit under ("prior", ...): "none", "jc" (the
            task's hand-made joint targets), "text" (its text prompt) or "jc+text"; see priors.py.
        actuation: the PD gains and action scale (a name of assets.humanoid.ACTUATIONS): a policy
            runs on the actuation it was trained on, which its checkpoint names.
        nthread: physics threads (default: torch's thread count, at most num_envs, so that
            torch.set_num_threads caps the whole process).
        seed: seed of the env's generator (resets, tasks and perturbation transforms draw from it).
        device: where the output tensors live; physics always runs on the CPU.
    """

    batch_locked = True
    INITIAL_STATE_POOL = 1024
    _has_frame_skip = True  # frame_skip is physics substeps inside _step, not repeated env steps

    def __init__(self, task: Task | None = None, num_envs: int = 1, *, reset_mode: str = "stand",
                 motion: MotionLibrary | None = None, random_heading: bool = True,
                 frame_skip: int = FRAME_SKIP, fall_height: float = 0.15, terminate_on_fall: bool = True,
                 success_termination: bool = False, max_episode_steps: int | None = None, priors: str = "none",
                 actuation: str = DEFAULT_ACTUATION, nthread: int | None = None, seed: int | None = None,
                 device: str | torch.device = "cpu") -> None:
        num_envs, frame_skip = _whole(num_envs, "num_envs"), _whole(frame_skip, "frame_skip")
        if reset_mode not in RESET_MODES:
            raise ValueError(f"reset_mode must be one of {RESET_MODES}, got {reset_mode!r}")
        if not (math.isfinite(fall_height) and fall_height >= 0):
            raise ValueError(f"fall_height must be a finite height >= 0 m, got {fall_height!r}")
        if priors not in PRIOR_MODES:
            raise ValueError(f"priors must be one of {PRIOR_MODES}, got {priors!r}")
        if max_episode_steps is not None:
            max_episode_steps = _whole(max_episode_steps, "max_episode_steps")
        actuation = get_actuation(actuation).name
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.actuation = actuation
        self.num_envs = num_envs
        self.frame_skip = frame_skip
        self.fall_height = fall_height
        self.terminate_on_fall = terminate_on_fall
        self.success_termination = success_termination
        self.max_episode_steps = max_episode_steps
        self.episode_step = np.zeros(num_envs, dtype=np.int64)
        self.reset_mode = reset_mode
        self.random_heading = random_heading
        self.rng = torch.Generator()
        if seed is not None:
            self.rng.manual_seed(seed)
        self.task = task if task is not None else UprightTask()
        self.motion = motion if motion is not None or reset_mode == "stand" else MotionLibrary(self.task.start_clips)
        spec = humanoid_spec(self.actuation)
        self.task.edit_scene(spec)
        self.model = spec.compile()
        self.control_dt = frame_skip * self.model.opt.timestep
        self.sim = BatchedSim(self.model, num_envs, nthread=nthread)
        self.physics = PhysicsParams(self.sim)
        self.nq_humanoid, self.nv_humanoid = self._humanoid_sizes()
        offset, scale = action_offset_scale(self.model, self.actuation)
        self._action_offset = np.array(offset)
        self._action_scale = np.array(scale)
        self.body_names = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, b)
                           for b in range(1, self.sim.num_bodies + 1)]
        self._non_foot = np.array([n not in FOOT_BODIES for n in self.body_names])
        self._stand_qpos = self.model.qpos0[: self.nq_humanoid].copy()
        self._pool: tuple[np.ndarray, np.ndarray] = (np.zeros((0, self.nq_humanoid)), np.zeros((0, self.nv_humanoid)))
        self._pool_next = 0
        self._physics_cache: tuple[int, TensorDictBase | None] = (-1, None)
        self.task.bind(self)
        self.priors = None if priors == "none" else Priors(self, priors)
        self._make_specs()

    def _humanoid_sizes(self) -> tuple[int, int]:
        """qpos/qvel widths of the humanoid, which comes first; task bodies' joints follow."""
        extra = [j for j in range(self.model.njnt) if self.model.jnt_bodyid[j] > self.sim.num_bodies]
        if not extra:
            return self.model.nq, self.model.nv
        return int(self.model.jnt_qposadr[extra[0]]), int(self.model.jnt_dofadr[extra[0]])

    def action_offset_scale(self) -> tuple[np.ndarray, np.ndarray]:
        """PD target = offset + scale * action, per actuator (copies)."""
        return self._action_offset.copy(), self._action_scale.copy()

    def actuated_qpos(self) -> np.ndarray:
        """qpos index of the hinge each actuator drives (7, 8, ... : actuators follow the joints)."""
        return self.model.jnt_qposadr[self.model.actuator_trnid[:, 0]].copy()

    def body_index(self, name: str) -> int:
        """Index of a humanoid body in the (N, bodies, ...) kinematics tensors."""
        try:
            return self.body_names.index(name)
        except ValueError:
            raise KeyError(f"no body {name!r}; bodies: {self.body_names}") from None

    # ----------------------------------------------------------------- specs
    def _make_specs(self) -> None:
        n, shape = self.num_envs, self.batch_size
        flag = lambda: Binary(n=1, shape=(n, 1), dtype=torch.bool, device=self.device)  # noqa: E731
        obs = Composite(
            {
                keys.OBSERVATION: Unbounded((n, observation_size(self.sim.num_bodies)), device=self.device),
                keys.PHYSICS: Composite(
                    friction=Unbounded((n, 1), device=self.device),
                    gravity=Unbounded((n, 3), device=self.device),
                    mass=Unbounded((n, 1), device=self.device),
                    shape=shape, device=self.device,
                ),
                keys.INVALID_PHYSICS: flag(),
                keys.INVALID_ACTION: flag(),
                keys.FALLEN: flag(),
                keys.SUCCESS: flag(),
                keys.SUCCESS_VALID: flag(),
            },
            shape=shape, device=self.device,
        )
        obs.update(self.task.observation_spec())
        if self.priors is not None:
            obs.update(prior_spec(n))
        self.observation_spec = obs
        self.action_spec = Bounded(low=-1.0, high=1.0, shape=(n, self.model.nu), device=self.device)
        self.reward_spec = Unbounded((n, 1), device=self.device)
        self.full_done_spec = Composite(
            {k: flag() for k in (keys.DONE, keys.TERMINATED, keys.TRUNCATED)}, shape=shape, device=self.device
        )

    # ----------------------------------------------------------------- state
    def set_state(self, env_ids: np.ndarray | torch.Tensor, qpos: torch.Tensor | np.ndarray,
                  qvel: torch.Tensor | np.ndarray) -> None:
        """Put envs env_ids at the given humanoid qpos (n, nq) and qvel (n, nv), world frame.

        A non-finite or exploding value (|x| > MAX_STATE) is refused: MuJoCo would reset that
        simulation inside the call, unseen, and the env would carry on from the default pose."""
        qpos, qvel = np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64)
        bad = ~(np.isfinite(qpos).all(axis=-1) & np.isfinite(qvel).all(axis=-1))
        bad |= (np.abs(qpos) > MAX_STATE).any(axis=-1) | (np.abs(qvel) > MAX_STATE).any(axis=-1)
        if bad.any():
            raise ValueError(f"set_state: the states of envs {np.asarray(env_ids)[bad].tolist()} are non-finite or "
                             f"exploding (|value| > {MAX_STATE:g}); refused")
        self.sim.set_state(np.asarray(env_ids), qpos, qvel)

    def _context(self, action: np.ndarray | None) -> StepContext:
        """The state every task hook reads: the root, its heading and the fall flag computed once."""
        bodies = self.sim.body_arrays()
        return StepContext(
            bodies=bodies,
            root=bodies.pos[:, 0],
            heading=heading(bodies.rot),
            fallen=self.fallen()[:, 0],
            qpos=self.sim.qpos,
            qvel=self.sim.qvel,
            action=action,
            episode_step=self.episode_step,
        )

    def _initial_state(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) for `count` new episodes, taken from a pool drawn in one vectorised batch
        (per-call sampling cost more than the physics step when a few envs reset every step)."""
        if self._pool_next + count > len(self._pool[0]):
            self._pool = self._draw_initial_states(max(self.INITIAL_STATE_POOL, count))
            self._pool_next = 0
        i = self._pool_next
        self._pool_next += count
        return self._pool[0][i : i + count], self._pool[1][i : i + count]

    def _draw_initial_states(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        if self.reset_mode == "motion":
            clip, times = self.motion.sample(count, self.rng)
            qpos, qvel, lowest = self.motion.pose(clip, times)
            qpos[:, :2] = 0.0
            qpos[:, 2] -= lowest.clamp(max=0.0)  # mocap feet sink up to 6 cm: start on the floor
        else:
            qpos = torch.from_numpy(self._stand_qpos).repeat(count, 1)
            qvel = torch.zeros(count, self.nv_humanoid, dtype=torch.float64)
        if self.task.faces_forward:
            yaw = -quat_yaw(qpos[:, 3:7])
        elif self.random_heading:
            yaw = (torch.rand(count, generator=self.rng, dtype=torch.float64) * 2 - 1) * math.pi
        else:
            yaw = None
        if yaw is not None:
            qpos[:, 3:7] = quat_mul(quat_from_yaw(yaw), qpos[:, 3:7])
            qvel[:, :3] = rotate_z(qvel[:, :3], yaw)
        return qpos.numpy(), qvel.numpy()

    # ----------------------------------------------------------------- reset
    def reset_ids(self, tensordict: TensorDictBase | None) -> np.ndarray:
        """Ids of the envs a reset call concerns (all when there is no "_reset" mask)."""
        mask = None if tensordict is None else tensordict.get(keys.RESET, None)
        if mask is None:
            return np.arange(self.num_envs)
        return np.flatnonzero(mask.reshape(self.num_envs).cpu().numpy())

    @_on_cpu
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        ids = self.reset_ids(tensordict)
        if ids.size:
            states = self.task.initial_states(ids)
            qpos, qvel = states if states is not None else self._initial_state(ids.size)
            self.set_state(ids, qpos, qvel)
            self.episode_step[ids] = 0
            self.task.reset(ids, self._context(None))
        flags = [np.zeros((self.num_envs, 1), dtype=bool) for _ in range(6)]  # separate: never aliased
        ctx = self._context(None)
        return self._output(ctx, None, *flags[:4], ctx.fallen[:, None], (flags[4], flags[5]))

    # ------------------------------------------------------------------ step
    @_on_cpu
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(keys.ACTION, None)
        if action is None:
            raise ValueError(f"the step's TensorDict has no {keys.ACTION!r} entry")
        expected = (self.num_envs, self.model.nu)
        if tuple(action.shape) != expected:
            raise ValueError(f"action must have shape {expected} (num_envs, actuators), got {tuple(action.shape)}")
        if action.is_complex():
            raise ValueError(f"action must be real, got {action.dtype}")
        a = action.detach().to(torch.float64).cpu().numpy()
        invalid_action = ~np.isfinite(a).all(axis=1, keepdims=True)
        if invalid_action.any():
            a[invalid_action[:, 0]] = 0.0
        np.clip(a, -1.0, 1.0, out=a)
        self.sim.ctrl[:] = self._action_offset + self._action_scale * a
        failed = self.sim.step(self.frame_skip)
        invalid_physics = np.zeros((self.num_envs, 1), dtype=bool)
        if failed.size:
            invalid_physics[failed] = True
            stand = np.broadcast_to(self._stand_qpos, (failed.size, self.nq_humanoid))
            self.sim.set_state(failed, stand, np.zeros((failed.size, self.nv_humanoid)))
        self.episode_step += 1
        ctx = self._context(a)
        self.task.after_step(ctx)  # the step's quantities, once; the hooks below only read them
        reward = np.asarray(self.task.reward(ctx), dtype=np.float32).reshape(self.num_envs, 1)
        if failed.size:
            reward[failed] = 0.0
        terminated = invalid_physics | self.task.terminated(ctx).reshape(self.num_envs, 1)
        fallen = ctx.fallen[:, None]
        if self.terminate_on_fall:
            terminated = terminated | fallen
        truncated = self.task.truncated(ctx).reshape(self.num_envs, 1)
        if self.max_episode_steps is not None:
            truncated = truncated | (self.episode_step >= self.max_episode_steps)[:, None]
        truncated = truncated & ~terminated
        success = tuple(s.reshape(self.num_envs, 1) for s in self.task.update(ctx, (terminated | truncated)[:, 0]))
        return self._output(ctx, reward, terminated, truncated, invalid_physics, invalid_action, fallen, success)

    def get_extra_state(self) -> dict:
        """The task's learnt state (see Task.state_dict), so that this env's state_dict carries it."""
        return {"task_name": self.task.name, "task": self.task.state_dict()}

    def set_extra_state(self, state: dict) -> None:
        if state.get("task_name", self.task.name) != self.task.name:
            raise ValueError(f"the saved env state is of a {state['task_name']} env, this is a {self.task.name} env")
        self.task.load_state_dict(state["task"])

    def fallen(self) -> np.ndarray:
        """(N, 1) bool: a body other than the feet is below fall_height."""
        heights = self.sim.body_arrays().pos[:, self._non_foot, 2]
        return (heights < self.fall_height).any(axis=1, keepdims=True)

    def _output(self, ctx: StepContext, reward: np.ndarray | None, terminated: np.ndarray,
                truncated: np.ndarray, invalid_physics: np.ndarray, invalid_action: np.ndarray,
                fallen: np.ndarray, success: tuple[np.ndarray, np.ndarray]) -> TensorDictBase:
        terminated, truncated = torch.from_numpy(terminated), torch.from_numpy(truncated)
        out = TensorDict(
            {
                keys.OBSERVATION: state_observation(ctx.bodies, ctx.heading),
                keys.PHYSICS: self._physics_entries(),
                keys.INVALID_PHYSICS: torch.from_numpy(invalid_physics),
                keys.INVALID_ACTION: torch.from_numpy(invalid_action),
                keys.FALLEN: torch.from_numpy(fallen),
                keys.SUCCESS: torch.from_numpy(success[0]),
                keys.SUCCESS_VALID: torch.from_numpy(success[1]),
                keys.DONE: terminated | truncated,
                keys.TERMINATED: terminated,
                keys.TRUNCATED: truncated,
            },
            batch_size=self.batch_size,
        )
        if reward is not None:
            out.set(keys.REWARD, torch.from_numpy(reward))
        for key, value in self.task.observe(ctx).items():
            out.set(key, torch.from_numpy(value))
        if self.priors is not None:
            for key, value in self.priors(ctx).items():
                out.set(key, value)
        return out.to(self.device) if self.device != torch.device("cpu") else out

    def _physics_entries(self) -> TensorDictBase:
        """The ("physics", ...) entries, rebuilt only after the parameters change (never mutated)."""
        p = self.physics
        if self._physics_cache[0] != p.version:
            entries = TensorDict(
                friction=torch.tensor(p.friction[:, None], dtype=torch.float32),
                gravity=torch.tensor(p.gravity, dtype=torch.float32),
                mass=torch.tensor(p.mass[:, None], dtype=torch.float32),
                batch_size=self.batch_size,
            )
            self._physics_cache = (p.version, entries)
        return self._physics_cache[1]

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self.rng.manual_seed(int(seed))
            self._pool_next = len(self._pool[0])  # redraw: the next episodes follow the new seed
