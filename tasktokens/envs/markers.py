"""Markers a rendering draws for a task's targets (arrows, spheres): plain tuples, so that tasks can
describe them without importing the renderer."""

from __future__ import annotations

import mujoco
import numpy as np

Marker = tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # type, size(3), pos(3), mat(9), rgba(4)


def arrow(start: np.ndarray, direction: np.ndarray, length: float, rgba: tuple) -> Marker:
    """An arrow marker from `start` along `direction` (3-vectors)."""
    quat, mat = np.zeros(4), np.zeros(9)
    mujoco.mju_quatZ2Vec(quat, np.asarray(direction, dtype=np.float64))
    mujoco.mju_quat2Mat(mat, quat)
    size = np.array([0.03, 0.03, max(length, 0.05)])
    return mujoco.mjtGeom.mjGEOM_ARROW.value, size, np.asarray(start, float), mat, np.asarray(rgba, float)


def sphere(pos: np.ndarray, radius: float, rgba: tuple) -> Marker:
    return (mujoco.mjtGeom.mjGEOM_SPHERE.value, np.array([radius] * 3), np.asarray(pos, float),
            np.eye(3).flatten(), np.asarray(rgba, float))
