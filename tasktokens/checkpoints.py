"""Checkpoint files written so that a killed run never leaves a half-written one."""

from __future__ import annotations

from pathlib import Path

import torch


def atomic_save(record: dict, path: str | Path) -> None:
    """torch.save to a temporary file beside `path`, then rename it over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(record, tmp)
    tmp.replace(path)
