"""The names a user types: the paper's tasks and the training methods (a leaf module, so that the
command line can offer them without importing torch)."""

TRAINABLE_TASKS = ("direction", "steering", "reach", "strike", "long_jump")  # tracking and upright serve pretraining
METHODS = ("task_tokens", "finetune", "ppo")
EVAL_METHODS = (*METHODS, "jc_only")  # J.C. only: the frozen BFM on the hand-made priors, nothing trained
ACTUATION_NAMES = ("deepmimic", "amp")  # the humanoid's PD gains and action scale (assets.humanoid.ACTUATIONS)
DEFAULT_ACTUATION = "deepmimic"  # every checkpoint that names none was trained on it
