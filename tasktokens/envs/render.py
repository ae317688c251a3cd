"""Headless rendering of HumanoidEnv rollouts, with each task's targets drawn as markers.

Needs an OpenGL backend: set MUJOCO_GL=egl (GPU or Mesa) or osmesa before importing mujoco.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np
import torch

from tasktokens import keys

if TYPE_CHECKING:
    from tasktokens.envs.humanoid import HumanoidEnv  # for typing only: the env does not import this module


def render_rollout(env: HumanoidEnv, steps: int, policy: Callable[[torch.Tensor], torch.Tensor] | None = None,
                   env_id: int = 0, width: int = 480, height: int = 360) -> list[np.ndarray]:
    """Frames (H, W, 3) uint8 of env `env_id` over `steps` control steps (random actions by default).

    The camera follows the humanoid and keeps the task's focus points (a box, a target) in view.
    """
    renderer = mujoco.Renderer(env.model, height, width)
    frames = []
    td = env.reset()
    try:
        for _ in range(steps):
            frames.append(_frame(env, renderer, env_id))
            action = policy(td) if policy is not None else env.action_spec.rand()
            _, td = env.step_and_maybe_reset(td.set(keys.ACTION, action))
        frames.append(_frame(env, renderer, env_id))
    finally:
        renderer.close()
    return frames


def _camera(env: HumanoidEnv, env_id: int) -> mujoco.MjvCamera:
    points = np.array([env.sim.xpos[env_id, 1], *env.task.focus(env_id)])
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = points.mean(axis=0)
    camera.distance = 3.5 + 1.2 * float(np.ptp(points[:, :2], axis=0).max())
    camera.azimuth, camera.elevation = 120.0, -20.0
    return camera


def _frame(env: HumanoidEnv, renderer: mujoco.Renderer, env_id: int) -> np.ndarray:
    data = env.sim.batch.get_data(env_id)
    mujoco.mj_forward(env.model, data)
    renderer.update_scene(data, camera=_camera(env, env_id))
    scene = renderer.scene
    for geom_type, size, pos, mat, rgba in env.task.markers(env_id):
        if scene.ngeom >= scene.maxgeom:
            break
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], geom_type, size, pos, mat, rgba)
        scene.ngeom += 1
    return renderer.render().copy()


def write_video(frames: list[np.ndarray], path: str | Path, fps: int = 30) -> Path:
    """Write frames as an MP4 (needs imageio with its ffmpeg plugin: pip install -e ".[video]")."""
    try:
        import imageio.v3 as iio
    except ImportError:
        raise ImportError('writing MP4 needs imageio[ffmpeg]: pip install -e ".[video]"') from None
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        iio.imwrite(path, np.stack(frames), fps=fps)
    except Exception as e:
        raise RuntimeError(f"could not write {path} ({e}); MP4 needs the ffmpeg plugin: "
                           'pip install -e ".[video]"') from e
    return path
