"""Loggers: the CSV logs of a resumed run cut back to its checkpoint, and Weights & Biases,
offline when it cannot be reached."""

from __future__ import annotations

import os
import socket
from pathlib import Path

WANDB_HOST = ("api.wandb.ai", 443)


def drop_rows_after(log_dir: str | Path, frames: int) -> None:
    """Cut every CSV scalar log under log_dir/scalars back to the rows of steps <= frames: a run
    resumed from its checkpoint at `frames` logs the steps after it again, which a killed run had
    already written once."""
    for path in sorted(Path(log_dir, "scalars").glob("*.csv")):
        lines = path.read_text().splitlines()
        kept = [line for line in lines if line and float(line.split(",", 1)[0]) <= frames]
        if len(kept) != len(lines):
            path.write_text("".join(line + "\n" for line in kept))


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
