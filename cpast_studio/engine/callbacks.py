"""Training callbacks: functions a model asks the trainer to call at given steps."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, auto
from typing import Any, Callable, Dict, List, Optional


class TrainingCallbackLocation(Enum):
    BEFORE_TRAIN_ITERATION = auto()
    AFTER_TRAIN_ITERATION = auto()


@dataclass
class TrainingCallbackAttributes:
    """What a model may need from the trainer to build its callbacks."""

    optimizers: Any
    pipeline: Any


class TrainingCallback:
    """Calls `func(step=step, *args, **kwargs)` every `update_every_num_iters` steps."""

    def __init__(
        self,
        where_to_run: List[TrainingCallbackLocation],
        func: Callable,
        update_every_num_iters: Optional[int] = 1,
        iters: Optional[tuple] = None,
        args: Optional[list] = None,
        kwargs: Optional[Dict[str, Any]] = None,
    ):
        self.where_to_run = where_to_run
        self.func = func
        self.update_every_num_iters = update_every_num_iters
        self.iters = iters
        self.args = args or []
        self.kwargs = kwargs or {}

    def run_callback_at_location(self, step: int, location: TrainingCallbackLocation) -> None:
        if location not in self.where_to_run:
            return
        due = (self.update_every_num_iters is not None and step % self.update_every_num_iters == 0) or (
            self.iters is not None and step in self.iters
        )
        if due:
            self.func(*self.args, step=step, **self.kwargs)
