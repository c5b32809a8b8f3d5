"""Checkpoints of a design's iteration loop: written atomically into the result directory every
``every`` iterations and when the process is asked to stop (SIGINT, SIGTERM), read back by
``resume``.

A loop uses it like this::

    ckpt = Checkpoints(out, every=settings.checkpoint_every, resume=resume, identity=problem_dict)
    saved = ckpt.load()                        # None, or what the last run saved
    with ckpt.guard():                         # SIGINT/SIGTERM: finish the iteration, save, stop
        while it < max_iter:
            ...one iteration...
            it += 1
            ckpt.step(it, lambda: {"x": x, "optimizer": opt.state_dict(), ...})

A checkpoint holds the method's state (optimizer state, duals, fields, its own random
generators), the iteration count, torch's and Python's global random states and the elapsed
time, so a resumed run continues exactly where the saved one was (within one process setup: same
thread count, same libraries).
"""

from __future__ import annotations

import contextlib
import io
import random
import signal
import threading
import time
from pathlib import Path

import torch

from torchfem.errors import TorchFEMError

from .result import write_atomic

__all__ = ["CHECKPOINT", "Checkpoints", "Interrupted"]

CHECKPOINT = "checkpoint.pt"


class Interrupted(KeyboardInterrupt):
    """A run stopped by SIGINT/SIGTERM after saving its checkpoint (``--resume`` continues)."""

    def __init__(self, message: str, iteration: int):
        super().__init__(message)
        self.iteration = iteration


class Checkpoints:
    """Save and restore a design loop's state in ``out/checkpoint.pt``.

    Parameters
    ----------
    out : the result directory, or None (no checkpoints, nothing to resume).
    every : save every this many iterations (0: only when stopped by a signal, and at the end).
    resume : continue from the checkpoint in ``out``; it must exist and belong to the same
        ``identity``.
    identity : what a checkpoint must agree on to be resumed (the problem and the settings that
        change the iterates, as plain data; an iteration cap may differ).
    """

    def __init__(self, out, *, every: int = 0, resume: bool = False, identity=None):
        if every < 0:
            raise TorchFEMError(f"checkpoint_every must be >= 0, got {every}")
        self.path = None if out is None else Path(out) / CHECKPOINT
        self.every = int(every)
        self.resume = bool(resume)
        self.identity = identity
        self.resumed_from: int | None = None
        self._stop: str | None = None
        self._elapsed0 = 0.0
        self._t0 = time.perf_counter()
        if self.resume and self.path is None:
            raise TorchFEMError("resume needs the result directory (out) that holds the checkpoint")

    # ------------------------------------------------------------------ reading
    def load(self) -> dict | None:
        """The saved state (restoring the random number generators), or None without resume."""
        if not self.resume:
            return None
        if not self.path.is_file():
            raise TorchFEMError(
                f"no checkpoint to resume in {str(self.path.parent)!r} ({CHECKPOINT} is missing); "
                "drop --resume to start a new run"
            )
        try:
            saved = torch.load(self.path, map_location="cpu", weights_only=False)
        except Exception as exc:  # a truncated or foreign file: say which, not pickle's words
            raise TorchFEMError(
                f"{str(self.path)!r} is not a readable checkpoint ({exc})"
            ) from None
        if not isinstance(saved, dict) or "iteration" not in saved:
            raise TorchFEMError(f"{str(self.path)!r} is not a checkpoint of this toolkit")
        if saved.get("identity") != self.identity:
            raise TorchFEMError(
                f"{str(self.path)!r} belongs to a different problem or settings; remove it or "
                "drop --resume"
            )
        _set_rng(saved["rng"])
        self.resumed_from = int(saved["iteration"])
        self._elapsed0 = float(saved.get("elapsed_s", 0.0))
        return saved["state"]

    @property
    def elapsed(self) -> float:
        """Seconds spent on this run, the saved runs' time included."""
        return self._elapsed0 + time.perf_counter() - self._t0

    # ------------------------------------------------------------------ writing
    def step(self, iteration: int, state, *, last: bool = False) -> None:
        """After an iteration: save when due (every ``every``, at the ``last`` one, or after a
        stop request), then raise :class:`Interrupted` if a signal asked the run to stop.
        ``state`` is the state dict or a function returning it (called only when saving)."""
        stopping = self._stop is not None
        due = self.every and iteration % self.every == 0
        if self.path is not None and (due or last or stopping):
            self.save(iteration, state() if callable(state) else state)
        if stopping:
            where = f"; checkpoint at iteration {iteration}" if self.path is not None else ""
            raise Interrupted(f"stopped by {self._stop}{where}", iteration)

    def save(self, iteration: int, state: dict) -> None:
        """Write the checkpoint now (atomically: a crash leaves the previous one intact)."""
        if self.path is None:
            return
        payload = {
            "identity": self.identity,
            "iteration": int(iteration),
            "state": state,
            "rng": _get_rng(),
            "elapsed_s": self.elapsed,
        }
        buf = io.BytesIO()
        torch.save(payload, buf)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(self.path, buf.getvalue())

    @contextlib.contextmanager
    def guard(self):
        """Within the block, SIGINT and SIGTERM ask the loop to stop at the end of the current
        iteration (saving first) instead of killing it mid-write. A second SIGINT interrupts at
        once. Only the main thread can own signal handlers; elsewhere this does nothing."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return

        def handler(signum, frame):
            if self._stop is not None and signum == signal.SIGINT:
                raise KeyboardInterrupt
            self._stop = signal.Signals(signum).name

        old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for s, h in old.items():
                signal.signal(s, h)


def _get_rng() -> dict:
    return {
        "torch": torch.get_rng_state(),
        "python": random.getstate(),
    }


def _set_rng(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    random.setstate(state["python"])
