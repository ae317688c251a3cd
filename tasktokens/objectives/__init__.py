"""Losses: PPO for Task Tokens (issue 5) and the BFM's distillation."""
