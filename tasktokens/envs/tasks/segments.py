"""Success per evaluation window (segment), as the Task Tokens paper counts it.

A segment runs from a goal change to the next change or to the episode's end. Its steps after a
grace period are measured; the segment fails if the success condition is false at any measured
step, and a failure is final for that segment. When a segment closes, its result is emitted once
(`success`, valid where `valid`); segments that closed before any step was measured are not
counted. Every env has its own segments, and a new segment starts from a clean slate (the
reference code accumulated failures over the whole run; we count per segment: SPEC fix).
"""

from __future__ import annotations

import numpy as np


class SegmentTracker:
    """Per-env segment clocks and failure flags.

    Args:
        num_envs: envs in the batch.
        grace_steps: steps after a segment starts before its condition is measured.
    """

    def __init__(self, num_envs: int, grace_steps: int) -> None:
        if grace_steps < 0:
            raise ValueError(f"grace_steps must be >= 0, got {grace_steps}")
        self.grace_steps = grace_steps
        self.steps = np.zeros(num_envs, dtype=np.int64)  # steps into the current segment
        self.lengths = np.zeros(num_envs, dtype=np.int64)  # steps the current segment lasts
        self.failed = np.zeros(num_envs, dtype=bool)
        self.measured = np.zeros(num_envs, dtype=bool)

    def start(self, env_ids: np.ndarray, lengths: np.ndarray | int) -> None:
        """Open a new segment of `lengths` steps in envs env_ids."""
        self.steps[env_ids] = 0
        self.lengths[env_ids] = lengths
        self.failed[env_ids] = False
        self.measured[env_ids] = False

    def record(self, ok: np.ndarray) -> None:
        """Count one step; `ok` (N,) bool is the success condition at this step."""
        self.steps += 1
        in_window = self.steps > self.grace_steps
        self.measured |= in_window
        self.failed |= in_window & ~ok

    def due(self) -> np.ndarray:
        """(N,) bool: envs whose segment has run its length (their goal changes now)."""
        return self.steps >= self.lengths

    def close(self, closing: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Results of the segments that close now: (success, valid), both (N,) bool.

        The closed envs must then `start` a new segment (or the episode ends and reset does).
        """
        valid = closing & self.measured
        return valid & ~self.failed, valid

    def advance(self, ok: np.ndarray, ended: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """record + close for a task whose goal changes when a segment is due.

        Returns (success, valid, change): change are the ids of envs whose episode goes on and
        whose segment is due, which need a new goal (and `start`).
        """
        self.record(ok)
        due = self.due()
        success, valid = self.close(due | ended)
        return success, valid, np.flatnonzero(due & ~ended)
