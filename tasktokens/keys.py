"""Every TensorDict key tasktokens reads or writes, named once.

Nested keys are tuples, as TensorDict expects. Import the constants instead of
spelling the strings, so that a rename happens in one place.
"""

# Standard torchrl keys, named here so that modules import them from one place.
ACTION = "action"
LOC = "loc"  # a Gaussian policy's mean and std, before torchrl samples the action
SCALE = "scale"
VALUE_TARGET = "value_target"  # what torchrl's GAE writes
REWARD = "reward"
DONE = "done"
TERMINATED = "terminated"
TRUNCATED = "truncated"
RESET = "_reset"

# The MaskedMimic-style state observation in the heading frame (see envs/observations.py).
OBSERVATION = "observation"

# Per-simulation physics parameters, echoed so that loggers, critics and sweeps can see them.
PHYSICS = "physics"
FRICTION = (PHYSICS, "friction")
GRAVITY = (PHYSICS, "gravity")
MASS = (PHYSICS, "mass")

# Faults the env recovered from, one flag per env and step (never NaN observations).
INVALID_PHYSICS = "invalid_physics"
INVALID_ACTION = "invalid_action"
# A body other than the feet is below the env's fall height at this step (a fall ends a training
# episode; evaluation counts the episodes in which one happened).
FALLEN = "fallen"

# Task entries: the goal the task encoder reads, and success bookkeeping.
TASK = "task"
TASK_GOAL = (TASK, "goal")
SUCCESS = "success"  # a success window closed at this step, and succeeded...
SUCCESS_VALID = "success_valid"  # ...where this is True (no window closed elsewhere)
# Direction and Steering also close each window under a second, averaged rule (the speed over the
# last second instead of every step's), beside the paper's: its result and validity.
SUCCESS_1S = (TASK, "success_1s")
SUCCESS_1S_VALID = (TASK, "success_1s_valid")
TASK_ERROR = "task_error"  # the task's continuous error (speed error, hand distance, ...)
TASK_BODY_POS = (TASK, "body_pos")  # egocentric head and pelvis positions (the task encoder's and critic's)
TASK_TOKENS = ("tokens", "task")  # the task encoder's output, the BFM's extra tokens

# Prior tokens' raw inputs (sparse future targets, text); the layout is in envs/priors.py.
PRIOR = "prior"

# A distillation batch: the unmasked future the posterior reads, the expert's action label.
FUTURE = "future"
LABEL = "label"

# Transforms that make_env adds.
EPISODE_REWARD = "episode_reward"
STEP_COUNT = "step_count"
