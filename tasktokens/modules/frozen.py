"""Slim checkpoints of modules that run a frozen BFM: the frozen BFM's tensors are left out (they
live in the BFM's own checkpoint) and its content hash is kept, so that a slim state_dict is only
ever loaded against the BFM it was trained with."""

from __future__ import annotations

import torch

from tasktokens.modules.bfm import BehaviorFoundationModel, content_hash


def frozen_bfms(module: torch.nn.Module) -> dict[str, torch.nn.Module]:
    """The frozen BFMs inside `module`, by their name in it."""
    return {name: m for name, m in module.named_modules() if isinstance(m, BehaviorFoundationModel) and m.frozen}


def slim_state_dict(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The state_dict without the frozen BFMs' tensors (they live in their own checkpoint)."""
    prefixes = tuple(f"{name}." for name in frozen_bfms(module))
    return {k: v for k, v in module.state_dict().items() if not (prefixes and k.startswith(prefixes))}


def bfm_hashes(module: torch.nn.Module) -> list[str]:
    """Content hashes of the frozen BFMs a module runs: what a slim checkpoint must be loaded against."""
    return [content_hash(m) for m in frozen_bfms(module).values()]


def load_slim_state_dict(module: torch.nn.Module, state: dict[str, torch.Tensor], hashes: list[str]) -> None:
    """Load a slim state_dict, refusing it when the module's frozen BFMs are not the ones it was saved with."""
    current = bfm_hashes(module)
    if current != list(hashes):
        raise ValueError(f"this checkpoint was trained against BFM {hashes or 'none'}, not {current or 'none'}: "
                         "load the BFM it was trained with")
    missing, unexpected = module.load_state_dict(state, strict=False)
    prefixes = tuple(f"{name}." for name in frozen_bfms(module))
    missing = [k for k in missing if not (prefixes and k.startswith(prefixes))]
    if missing or unexpected:
        raise ValueError(f"checkpoint does not fit the module: missing {missing}, unexpected {unexpected}")
