"""Losses: PPO for Task Tokens and the BFM's distillation."""

from tasktokens.objectives.ppo import TaskTokensPPOLoss, make_gae, make_ppo_loss

__all__ = ["TaskTokensPPOLoss", "make_gae", "make_ppo_loss"]
