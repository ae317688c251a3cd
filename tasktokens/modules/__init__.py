"""The networks: prior-token encoders, the BFM, the task encoder, and the actor graphs built on them."""

from tasktokens.modules.actors import (make_critic, make_finetune_actor, make_jc_actor, make_mlp_actor,
                                       make_task_token_actor)
from tasktokens.modules.bfm import BFMConfig, BehaviorFoundationModel, load_bfm, save_bfm
from tasktokens.modules.task_encoder import TaskEncoder

__all__ = ["BFMConfig", "BehaviorFoundationModel", "TaskEncoder", "load_bfm", "make_critic", "make_finetune_actor",
           "make_jc_actor", "make_mlp_actor", "make_task_token_actor", "save_bfm"]
