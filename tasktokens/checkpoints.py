"""Checkpoint files: written so that a killed run never leaves a half-written one, read without
running code, and one trainer per run directory."""

from __future__ import annotations

import errno
import fcntl
import os
import pickle
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import torch

from tasktokens.names import DEFAULT_ACTUATION


class CheckpointError(ValueError):
    """A checkpoint file that cannot be read: the message names the file and what is wrong."""


class RunDirInUse(RuntimeError):
    """Another live trainer holds the run directory."""


def atomic_save(record: dict, path: str | Path) -> None:
    """torch.save to a temporary file of its own beside `path`, flushed to disk, then renamed over
    `path`. A save that fails (a full disk) removes its temporary file and leaves `path` as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.fchmod(fd, 0o666 & ~umask)  # the permissions a plain open() would give, not mkstemp's 0600
        with os.fdopen(fd, "wb") as f:
            torch.save(record, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(e, OSError) and e.errno == errno.ENOSPC:
            raise OSError(errno.ENOSPC, f"no space left on the device to write {path} "
                                        "(the previous checkpoint is kept)") from None
        if isinstance(e, RuntimeError) and "unexpected pos" in str(e):  # torch's word for a full disk
            raise OSError(errno.ENOSPC, f"could not write {path}: the disk is full "
                                        "(the previous checkpoint is kept)") from None
        raise


# What a checkpoint may hold beyond torch's defaults: plain numpy arrays and scalars of the
# numeric dtypes (a task's curriculum), nothing that calls other code.
_NUMERIC = (np.float16, np.float32, np.float64, np.int8, np.int16, np.int32, np.int64, np.uint8, np.bool_)
_NUMPY_ARRAYS = [np.ndarray, np.dtype, *{type(np.dtype(t)) for t in _NUMERIC},
                 getattr(np, "_core", getattr(np, "core", None)).multiarray._reconstruct,
                 getattr(np, "_core", getattr(np, "core", None)).multiarray.scalar]


def load_checkpoint(path: str | Path) -> dict:
    """A checkpoint's record, read with torch's weights_only loader: tensors, numbers, strings,
    containers and numeric numpy arrays and scalars only, so that a file from someone else cannot run code when
    it is opened. Every unreadable file is refused with a CheckpointError that names it and the
    problem."""
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(f"{path} is a directory, not a checkpoint file")
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path} is empty (0 bytes): not a checkpoint")
    try:
        with torch.serialization.safe_globals(_NUMPY_ARRAYS):
            record = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        if "GLOBAL" in str(e):  # torch's weights_only loader met a class or function to call
            raise CheckpointError(f"{path} holds Python objects that could run code when loaded; refused "
                                  "(checkpoints of tasktokens hold only tensors and plain data)") from None
        raise CheckpointError(f"{path} is not a torch checkpoint (corrupt or another kind of file)") from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, ValueError, IndexError) as e:
        reason = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise CheckpointError(f"{path} is corrupt or truncated ({reason[:120]})") from None
    if not isinstance(record, dict):
        raise CheckpointError(f"{path} holds a {type(record).__name__}, not a checkpoint record")
    return record


def check_run_dir(run_dir: str | Path) -> Path:
    """Create `run_dir` if needed; refuse, naming it, a path that is a file or a directory that
    cannot be written (before anything is built or trained)."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise NotADirectoryError(f"run directory {run_dir} is a file, not a directory")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise PermissionError(f"cannot create run directory {run_dir}: {e.strerror}") from None
    if not os.access(run_dir, os.W_OK):
        raise PermissionError(f"run directory {run_dir} is not writable")
    return run_dir


CHECKPOINT_KINDS = ("task", "expert", "bfm")


def checkpoint_kind(record: dict) -> str:
    """What a checkpoint record is, from its keys: "task" (`tasktokens train`: task metadata),
    "expert" (a stage-1 tracking expert: an actor, no task), "bfm" (a BFM: a format version)."""
    if (record.get("metadata") or {}).get("task"):
        return "task"
    if "actor" in record:
        return "expert"
    if "format_version" in record:
        return "bfm"
    raise CheckpointError(f"a checkpoint of none of the kinds {CHECKPOINT_KINDS} (keys {sorted(record)[:6]})")


@contextmanager
def run_dir_lock(run_dir: str | Path) -> Iterator[None]:
    """Hold `run_dir` for one trainer: a second one on the same directory is refused with a line
    that names the holder's pid. The lock (an flock on run_dir/.lock) goes with the process, so a
    killed trainer leaves none behind; the temporary files of a save it was killed in are removed."""
    run_dir = check_run_dir(run_dir)
    handle = open(run_dir / ".lock", "a+")
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            raise RunDirInUse(f"run directory {run_dir} is in use by another trainer (pid {holder}); "
                               "wait for it or use another --run-dir") from None
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        for stale in run_dir.glob(".*.tmp"):  # left by a save that was killed; nobody else writes here
            stale.unlink(missing_ok=True)
        yield
    finally:
        handle.close()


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


def recorded_actuation(record: dict) -> str:
    """The actuation (assets.humanoid.ACTUATIONS) a checkpoint's policy acts on: its run metadata's
    (train_ppo) or its own entry (a BFM). Records older than the choice all used the default."""
    return (record.get("metadata") or {}).get("actuation") or record.get("actuation") or DEFAULT_ACTUATION


def env_actuation(env) -> str | None:
    """The actuation of a HumanoidEnv, bare or under a TransformedEnv; None for another env."""
    from tasktokens.envs.humanoid import HumanoidEnv

    base = _base_env(env) or env
    return base.actuation if isinstance(base, HumanoidEnv) else None


def check_actuation(record: dict, env, source: str | Path) -> None:
    """Refuse to run `source`'s policy on an env of another actuation: it would act with other
    gains than it learnt, and fail quietly."""
    want, have = recorded_actuation(record), env_actuation(env)
    if have is not None and want != have:
        raise ValueError(f"{source} was trained on the {want!r} actuation; this env has {have!r} "
                         f"(build it with make_env(..., actuation={want!r}))")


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
