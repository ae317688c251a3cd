"""Checkpoint files written so that a killed run never leaves a half-written one."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import torch


def atomic_save(record: dict, path: str | Path) -> None:
    """torch.save to a temporary file beside `path`, flushed to disk, then renamed over `path`."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save(record, f)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def env_state_dict(env) -> dict:
    """What a resumed run must restore of an env: its state_dict and, under a TransformedEnv (whose
    state_dict holds only its transforms'), the base env's (a HumanoidEnv's task curriculum)."""
    base = _base_env(env)
    return {"env": env.state_dict(), "base_env": base.state_dict() if base is not None else {}}


def load_env_state_dict(env, state: dict, source: str | Path) -> None:
    """Restore an env_state_dict into env; one saved from another env (other transforms, another
    task or clip set) is refused with a ValueError naming `source`, the file it came from."""
    try:
        env.load_state_dict(state["env"])
        base = _base_env(env)
        if base is not None:
            base.load_state_dict(state["base_env"])
    except (RuntimeError, ValueError) as e:
        raise ValueError(f"{source} does not fit this env ({str(e).splitlines()[0]}); "
                         f"restart (--restart) or use another run directory") from None


def _base_env(env):
    """The env under a TransformedEnv, else None. Not getattr: batched envs (SerialEnv,
    ParallelEnv) forward unknown attributes to their workers."""
    from torchrl.envs import TransformedEnv

    return env.base_env if isinstance(env, TransformedEnv) else None


def _is_stop(error: BaseException | None) -> bool:
    """A stop (SIGTERM as SystemExit, Ctrl-C), also when library code turned it into another error
    while handling it (a torchrl context manager raises RuntimeError on its way out)."""
    while error is not None:
        if isinstance(error, (SystemExit, KeyboardInterrupt)):
            return True
        error = error.__context__
    return False


@contextmanager
def save_at_exit(save: Callable[[], None]) -> Iterator[None]:
    """Call `save` when the block ends or is stopped, not when it fails: a run that broke keeps its
    last periodic checkpoint rather than its broken state."""
    try:
        yield
    except BaseException as e:
        if _is_stop(e):
            save()
        raise
    save()


def frozen_bfms(module: torch.nn.Module) -> dict[str, torch.nn.Module]:
    """The frozen BFMs inside `module`, by their name in it."""
    from tasktokens.modules.bfm import BehaviorFoundationModel

    return {name: m for name, m in module.named_modules() if isinstance(m, BehaviorFoundationModel) and m.frozen}


def slim_state_dict(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """The state_dict without the frozen BFMs' tensors (they live in their own checkpoint)."""
    prefixes = tuple(f"{name}." for name in frozen_bfms(module))
    return {k: v for k, v in module.state_dict().items() if not (prefixes and k.startswith(prefixes))}


def bfm_hashes(module: torch.nn.Module) -> list[str]:
    """Content hashes of the frozen BFMs a module runs: what a slim checkpoint must be loaded against."""
    from tasktokens.modules.bfm import content_hash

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
