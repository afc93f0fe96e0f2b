"""How training and the viewer share the model: a pause gate, and a lock they take in turns."""

from __future__ import annotations

import contextlib
import threading
from typing import Iterator

import torch


class ModelLock:
    """Training steps and render chunks take turns on the model. A chunk never starts while a
    step waits, except right after a step, when one waiting chunk goes first: a step waits for at
    most one chunk, and rendering still moves on while training runs flat out."""

    def __init__(self) -> None:
        self._condition = threading.Condition()
        self._busy = False
        self._steps_waiting = 0
        self._chunks_waiting = 0
        self._chunk_turn = False  # a step just ended and a chunk was waiting for it

    @contextlib.contextmanager
    def training_step(self) -> Iterator[None]:
        with self._condition:
            self._steps_waiting += 1
            self._condition.wait_for(lambda: not self._busy and not self._chunk_turn)
            self._steps_waiting -= 1
            self._busy = True
        try:
            yield
        finally:
            with self._condition:
                self._busy = False
                self._chunk_turn = self._chunks_waiting > 0
                self._condition.notify_all()

    @contextlib.contextmanager
    def render_chunk(self) -> Iterator[None]:
        with self._condition:
            self._chunks_waiting += 1
            self._condition.wait_for(lambda: not self._busy and (self._chunk_turn or self._steps_waiting == 0))
            self._chunks_waiting -= 1
            self._chunk_turn = False
            self._busy = True
        try:
            yield
        finally:
            with self._condition:
                self._busy = False
                self._condition.notify_all()


class PauseGate:
    """Pause / resume: `wait` blocks while paused (the trainer calls it before every step)."""

    def __init__(self) -> None:
        self._running = threading.Event()
        self._running.set()

    @property
    def paused(self) -> bool:
        return not self._running.is_set()

    def pause(self) -> None:
        self._running.clear()

    def resume(self) -> None:
        self._running.set()

    def wait(self) -> bool:
        """Block while paused; whether it had to wait."""
        if self._running.is_set():
            return False
        self._running.wait()
        return True


@contextlib.contextmanager
def inference_mode(model: torch.nn.Module, lock: ModelLock) -> Iterator[None]:
    """The model in eval mode and without autograd for one chunk of viewer work, between
    training steps (which find it back in the mode they left it)."""
    with lock.render_chunk(), torch.no_grad():
        was_training = model.training
        model.eval()
        try:
            yield
        finally:
            model.train(was_training)
