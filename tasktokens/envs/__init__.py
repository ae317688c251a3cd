"""Environments: the batched MuJoCo humanoid, its tasks, motion data and physics perturbations."""

from tasktokens.envs.factory import make_env
from tasktokens.envs.humanoid import HumanoidEnv
from tasktokens.envs.motion import MotionLibrary, MotionState

__all__ = ["HumanoidEnv", "MotionLibrary", "MotionState", "make_env"]
