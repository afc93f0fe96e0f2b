"""Steps skipped for a NaN or infinite loss or gradient, counted on the device: the training loop reads the
counts only when it reads the losses anyway (log and save steps), so a step never waits."""

from __future__ import annotations

from dataclasses import dataclass
from typing import List

import torch


@dataclass
class SkippedStepCounts:
    """What the host learns at a read."""

    in_a_row: int  # skipped steps up to and including the latest one (0: the latest step updated)
    longest_run: int  # the longest run of skipped steps since the previous read
    since_read: int  # skipped steps since the previous read


class SkippedSteps:
    def __init__(self, device: torch.device):
        self.in_a_row = torch.zeros((), device=device)
        self.longest_run = torch.zeros((), device=device)
        self.since_read = torch.zeros((), device=device)

    def add(self, skipped: torch.Tensor) -> None:
        """`skipped`: [] 1.0 when the step just queued made no update, else 0.0."""
        self.in_a_row = (self.in_a_row + 1) * skipped
        self.longest_run = torch.maximum(self.longest_run, self.in_a_row)
        self.since_read = self.since_read + skipped

    def tensors(self) -> List[torch.Tensor]:
        """The counts to read, in SkippedStepCounts' order."""
        return [self.in_a_row, self.longest_run, self.since_read]

    def read_done(self, values: List[float]) -> SkippedStepCounts:
        """The values read for `tensors()`; the next read counts from here."""
        self.longest_run = self.in_a_row.clone()
        self.since_read = torch.zeros_like(self.since_read)
        return SkippedStepCounts(*(round(value) for value in values))
