"""The panel's progress text: step, rays/s, losses and the time left."""

from __future__ import annotations

from typing import Dict, Optional

from cpast_studio.utils.durations import format_duration

SHOWN_METRICS = ("psnr",)  # besides every value whose name ends in "loss"


class MovingAverage:
    """An exponential moving average: recent values count most."""

    def __init__(self, smoothing: float = 0.1) -> None:
        self.smoothing = smoothing
        self.value: Optional[float] = None

    def add(self, value: float) -> None:
        self.value = value if self.value is None else self.value + self.smoothing * (value - self.value)


class StepRate:
    """Seconds per training step over recent steps; `restart` after a pause, so that the time
    spent paused does not count."""

    def __init__(self) -> None:
        self.average = MovingAverage()
        self._last: Optional[float] = None

    @property
    def seconds_per_step(self) -> Optional[float]:
        return self.average.value

    def tick(self, now: float) -> None:
        if self._last is not None:
            self.average.add(now - self._last)
        self._last = now

    def restart(self) -> None:
        self._last = None


def training_status(
    step: int, max_steps: int, values: Dict[str, float], rays_per_second: float, seconds_per_step: Optional[float], paused: bool,
    notice: str = "",
) -> str:
    """Markdown: state and step, rays/s and ETA, losses (`step` is the last one done, from 0), and
    the trainer's notice (a run that would take days) when there is one."""
    done = step + 1
    state = "Paused" if paused else "Training"
    eta = "" if seconds_per_step is None else f" · ETA {format_duration((max_steps - done) * seconds_per_step)}"
    shown = {name: value for name, value in values.items() if name.endswith("loss") or name in SHOWN_METRICS}
    numbers = " · ".join(f"{name} {value:.4g}" for name, value in shown.items())
    text = f"**{state}**: step {done} / {max_steps}  \n{rays_per_second:,.0f} rays/s{eta}  \n{numbers}"
    return f"{text}  \n**Note**: {notice}" if notice else text


def finished_status(steps: int) -> str:
    return f"**Finished run**: {steps} steps trained"
