"""`MemoryWriter`: the writer interface of `dpdjax.runner.Job.advance`, kept in memory.

The same three calls as `dpdjax.io.TrajectoryWriter` (``append_observables``,
``append_leaks``, ``write_frame``), for runs whose output is analysed in the same process
(experiments, tests) instead of written to HDF5.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["MemoryWriter"]


class MemoryWriter:
    """Observables, leak counts and frames of a run, in lists.

    Args:
      frame_fn: ``(run, state) -> value`` stored per frame (default: the positions as a
        host array); frames are written every ``run.frame_every`` steps.
      on_leaks: optional ``(step, row) -> None`` called after each leak row is kept
        (e.g. to save partial results while a long run goes on).
      keep_frames: False to keep no frames at all (``write_frame`` does nothing): for runs
        that only need their observables and leak counts, so a large system's positions
        are not copied to the host.

    Attributes:
      observables: name -> list of the 1-D sample arrays of each chunk (see `series`).
      leaks: one dict per leak check: ``step`` and the counts of
        `dpdjax.runner.Job.leak_count` (the index array ``leaked`` left out).
      frames: ``(step, frame_fn(run, state))`` per frame.
    """

    def __init__(self, frame_fn: Callable[[Any, Any], Any] | None = None,
                 on_leaks: Callable[[int, dict], None] | None = None,
                 keep_frames: bool = True):
        self.observables: dict[str, list[np.ndarray]] = {}
        self.leaks: list[dict] = []
        self.frames: list[tuple[int, Any]] = []
        self.frame_fn = frame_fn
        self.on_leaks = on_leaks
        self.keep_frames = keep_frames

    def append_observables(self, observables: dict) -> None:
        # as TrajectoryWriter: per-sample series only (1-D), not per-chunk arrays
        for name, values in observables.items():
            values = np.asarray(values)
            if values.ndim == 1:
                self.observables.setdefault(name, []).append(values)

    def append_leaks(self, step: int, leaks: dict) -> None:
        row = {"step": int(step), **{k: v for k, v in leaks.items() if k != "leaked"}}
        self.leaks.append(row)
        if self.on_leaks is not None:
            self.on_leaks(int(step), row)

    def write_frame(self, run, state) -> None:
        if not self.keep_frames:
            return
        value = (np.asarray(state.positions) if self.frame_fn is None
                 else self.frame_fn(run, state))
        self.frames.append((int(state.step), value))

    def series(self) -> dict[str, np.ndarray]:
        """Every observable as one array over all the chunks written so far."""
        return {name: np.concatenate(chunks) for name, chunks in self.observables.items()}

    def last(self, name: str):
        """The latest sample of an observable."""
        return self.observables[name][-1][-1]

    def chunk_ends(self, names=None) -> dict[str, list[float]]:
        """The last sample of each chunk, per observable (all of them, or those of
        ``names`` that were written): a short series for a long run."""
        names = self.observables if names is None else names
        return {name: [float(chunk[-1]) for chunk in self.observables[name]]
                for name in names if name in self.observables}
