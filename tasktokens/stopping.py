"""Stopping a run cleanly: SIGTERM (what `kill` and session ends send) becomes SystemExit, so that
training loops run their `finally` and write a last checkpoint, and a stop that a library's cleanup
turned into another error is found again behind it."""

from __future__ import annotations

import signal


def stop_on_sigterm() -> None:
    """Raise SystemExit on SIGTERM from here on."""

    def stop(signum, frame):
        raise SystemExit(f"stopped by signal {signum}")

    signal.signal(signal.SIGTERM, stop)


def interrupt_behind(error: BaseException) -> BaseException | None:
    """The SystemExit or KeyboardInterrupt that `error` was raised while handling, if any: torchrl's
    losses turn one raised inside them into a RuntimeError on its way out ("Converting a tensordict
    to boolean value is not permitted"), which would otherwise read as a crash."""
    seen = set()
    while error is not None and id(error) not in seen:
        if not isinstance(error, Exception):
            return error
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return None
