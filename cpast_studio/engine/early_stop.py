"""Why training stops before its last step, and the warning for a run that would take days.

A run stops early on a stop signal (SIGTERM or SIGINT, noted by `DeferredStop`) or when its time
budget (`--max-runtime`) would not hold another step and the save; with several processes the
replicas agree on the reason at every step, so that all of them stop after the same one.
"""

from __future__ import annotations

import shlex
import signal
import time
from typing import Optional, Sequence

from cpast_studio.utils.durations import format_duration
from cpast_studio.utils.stop_signals import DeferredStop, exit_status

TIME_BUDGET = 1
"""The stop code of the time budget; a signal's code is its exit status (130, 143), so the
largest code, the one all replicas agree on, is the most urgent reason."""
HINT_AFTER_STEPS = 3
"""Steps timed (after the first, which warms up) before the run's length is estimated."""
HINT_ABOVE_SECONDS = 86400.0
"""A run estimated to take longer than a day gets the warning."""


class StepClock:
    """Seconds per training step, measured from the end of the first step (its warm-up, the
    first kernels and allocations, would inflate a short average)."""

    def __init__(self) -> None:
        self._first_end: Optional[float] = None
        self._last_end: Optional[float] = None
        self.timed_steps = 0

    def step_done(self, now: Optional[float] = None) -> None:
        now = time.perf_counter() if now is None else now
        if self._first_end is None:
            self._first_end = now
        else:
            self.timed_steps += 1
        self._last_end = now

    @property
    def seconds_per_step(self) -> Optional[float]:
        return (self._last_end - self._first_end) / self.timed_steps if self.timed_steps else None


class StopConditions:
    """The stop signals and the time budget of one process."""

    def __init__(self, signals: DeferredStop, max_runtime_seconds: Optional[float], started: float) -> None:
        self.signals = signals
        self.max_runtime_seconds = max_runtime_seconds
        self.started = started  # time.perf_counter() when the run began (before its data loaded)

    def code(self, seconds_per_step: Optional[float], save_seconds: float, steps_left: int,
             now: Optional[float] = None) -> int:
        """0: go on; TIME_BUDGET when the next step and a save (as long as the last ones took)
        would end past the budget; or a signal's exit status."""
        if self.signals.signum is not None:
            return exit_status(self.signals.signum)
        if self.max_runtime_seconds is None or steps_left == 0:  # the last step done: the run ends anyway
            return 0
        now = time.perf_counter() if now is None else now
        needed = (seconds_per_step or 0.0) + save_seconds
        return TIME_BUDGET if now - self.started + needed > self.max_runtime_seconds else 0


def describe_stop(code: int) -> str:
    if code == TIME_BUDGET:
        return "the time budget (--max-runtime)"
    return signal.Signals(code - 128).name


RESUME_FLAGS_WITH_VALUE = ("--load-dir", "--load-step")
RESUME_FLAGS = ("--resume", "--no-resume")


def resume_command(argv: Sequence[str]) -> str:
    """The ns-train command line of this run with --resume instead of any --load-dir / --load-step."""
    kept, arguments = [], list(argv[1:])
    while arguments:
        argument = arguments.pop(0)
        flag = argument.split("=", 1)[0].replace("_", "-")
        if flag in RESUME_FLAGS_WITH_VALUE:
            if "=" not in argument and arguments:
                arguments.pop(0)
        elif flag not in RESUME_FLAGS:
            kept.append(argument)
    return shlex.join(["ns-train", *kept, "--resume"])


def slow_run_warning(seconds_per_step: float, steps_left: int, device_type: str, method_name: Optional[str],
                     faster_method: Optional[str]) -> Optional[str]:
    """One line when the steps left would take more than a day at the measured rate; None otherwise."""
    seconds_left = seconds_per_step * steps_left
    if seconds_left <= HINT_ABOVE_SECONDS:
        return None
    line = (f"at {seconds_per_step:.2g} s a step on this {device_type}, the {steps_left:,} steps left take about "
            f"{format_duration(seconds_left)}")
    if device_type == "cpu" and faster_method:
        return f"{line}; {method_name or 'this method'} is sized for a GPU: ns-train {faster_method} is its variant for a CPU"
    return f"{line}; --max-num-iterations sets fewer steps"
