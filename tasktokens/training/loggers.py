"""Loggers beyond the CSV one every run writes: Weights & Biases, offline when it cannot be reached."""

from __future__ import annotations

import os
import socket
from pathlib import Path

WANDB_HOST = ("api.wandb.ai", 443)


def _reachable(address: tuple[str, int], timeout: float = 2.0) -> bool:
    try:
        with socket.create_connection(address, timeout=timeout):
            return True
    except OSError:
        return False


def make_wandb_logger(run_dir: str | Path, exp_name: str, project: str = "tasktokens"):
    """A torchrl WandbLogger writing under run_dir; offline (sync later with `wandb sync`) when
    WANDB_MODE=offline or the W&B server cannot be reached."""
    try:
        import wandb  # noqa: F401
    except ImportError:
        raise ImportError('logging to W&B needs the wandb package: pip install -e ".[wandb]"') from None
    from torchrl.record.loggers.wandb import WandbLogger

    offline = os.environ.get("WANDB_MODE") == "offline" or not _reachable(WANDB_HOST)
    return WandbLogger(exp_name=exp_name, offline=offline, save_dir=str(run_dir), project=project)
