"""Trainer: the training loop, checkpoints, metrics.jsonl and the mesh written at the end."""

from __future__ import annotations

import contextlib
import json
import random
import signal
import sys
import time
from pathlib import Path
from typing import Dict, Optional

import numpy as np
import torch

from cpast_studio.engine import distributed, random_states
from cpast_studio.engine.callbacks import TrainingCallbackAttributes, TrainingCallbackLocation
from cpast_studio.engine.checkpoints import checkpoint_path, find_checkpoint, load_checkpoint, save_checkpoint
from cpast_studio.engine.early_stop import (
    HINT_AFTER_STEPS, TIME_BUDGET, StepClock, StopConditions, describe_stop, resume_command, slow_run_warning,
)
from cpast_studio.engine.optimizers import Optimizers
from cpast_studio.engine.skipped_steps import SkippedSteps
from cpast_studio.engine.trainer_config import TrainerConfig
from cpast_studio.utils.config_io import save_config
from cpast_studio.utils.durations import parse_duration
from cpast_studio.utils.errors import CpastUserError
from cpast_studio.utils.progress import progress_bar
from cpast_studio.utils.stop_signals import DeferredStop, Terminated, exit_status, ignore_stop_signals


def seed_everything(seed: int, deterministic: bool) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    # CPU index_put_(accumulate=True), the hash grid's backward, adds with float atomics across
    # threads unless deterministic algorithms are on; warn_only keeps CUDA ops without a
    # deterministic version running. torch.use_deterministic_algorithms also sets the flag of
    # torch.compile's inductor, and imports it to do so (2-7 s of every start); nothing here
    # compiles, so the flag is set where the kernels read it.
    torch._C._set_deterministic_algorithms(deterministic, warn_only=True)


def non_finite_gradients(parameters, device: torch.device) -> torch.Tensor:
    """1.0 (a device scalar, nothing read back) when a gradient holds a NaN or an infinity: a
    finite loss can have them (a ray tangent to a sphere once gave an infinite one)."""
    gradients = [parameter.grad for parameter in parameters if parameter.grad is not None]
    if not gradients:
        return torch.zeros((), device=device)
    return (~torch.stack([torch.isfinite(gradient).all() for gradient in gradients]).all()).float()


class Trainer:
    def __init__(self, config: TrainerConfig):
        self.started = time.perf_counter()  # the time budget counts the data loading too
        self.config = config
        self.rank, self.world_size = distributed.get_rank(), distributed.get_world_size()
        self.is_main = self.rank == 0  # the one process that writes files and talks to the user
        self.device = distributed.select_device(config.machine.device_type, distributed.get_local_rank())
        self.base_dir = config.get_base_dir()
        self.checkpoint_dir = config.get_checkpoint_dir()
        self.start_step = 0
        self.step = 0
        self.last_saved_step: Optional[int] = None
        self.last_save_seconds = 0.0  # the time budget must hold one more save
        self.max_runtime_seconds = None if config.max_runtime is None else parse_duration(config.max_runtime)

    def setup(self) -> None:
        seed_everything(self.config.machine.seed, self.config.machine.deterministic)
        # A bad checkpoint is reported before minutes go into loading photos.
        checkpoint_file, checkpoint = None, None
        if self.config.load_dir is not None:
            checkpoint_file = find_checkpoint(self.config.load_dir, self.config.load_step)
            checkpoint = load_checkpoint(checkpoint_file, self.device)
        # Each replica draws its own rays (seed + rank); the weights start equal (rank 0's).
        self.pipeline = self.config.pipeline.setup(device=self.device, seed=self.config.machine.seed + self.rank)
        if self.world_size > 1:
            distributed.broadcast_parameters(self.pipeline)
        torch.manual_seed(self.config.machine.seed + self.rank)  # the same streams as one process on rank 0
        self.optimizers = Optimizers(self.config.optimizers, self.pipeline.get_param_groups())
        attributes = TrainingCallbackAttributes(optimizers=self.optimizers, pipeline=self.pipeline)
        self.callbacks = self.pipeline.get_training_callbacks(attributes)
        self.grad_scaler = torch.amp.GradScaler("cuda", enabled=self.uses_mixed_precision)
        if checkpoint is not None:
            self._resume_from(checkpoint_file, checkpoint)
        self.viewer = None
        if not self.is_main:
            return
        self.base_dir.mkdir(parents=True, exist_ok=True)
        save_config(self.config, self.base_dir / "config.yml")
        train_outputs = self.pipeline.datamanager.train_dataparser_outputs
        train_outputs.save_dataparser_transform(self.base_dir / "dataparser_transforms.json")
        train_outputs.save_image_selection(self.base_dir / "dataparser_images.json")
        if self.config.vis == "viewer":
            from cpast_studio.viewer.viewer import Viewer

            self.viewer = Viewer(self.config.viewer, self.pipeline)
            print(f"Viewer at {self.viewer.url}")

    def _resume_from(self, path: Path, payload: dict) -> None:
        try:
            self.pipeline.load_state_dict(payload["pipeline"])
        except RuntimeError as error:  # another method, or other field sizes
            raise CpastUserError(f"{path}: does not fit this model ({str(error).splitlines()[0]})") from error
        self.optimizers.load_state_dict(payload["optimizers"], payload.get("schedulers", {}))
        if payload.get("scalers"):
            self.grad_scaler.load_state_dict(payload["scalers"])
        sampler = self.pipeline.datamanager.generator
        rng = payload.get("rng")
        replicas = rng.get("replicas") if rng is not None else None
        if replicas is not None and len(replicas) == self.world_size:  # each replica its own streams
            random_states.restore(replicas[self.rank], sampler, self.device)
        elif rng is not None and self.is_main:
            random_states.restore(rng, sampler, self.device)
        elif self.world_size > 1:  # streams of another number of replicas: the others start new ones
            random_states.reseed(self.config.machine.seed + self.rank + 1_000_003 * (payload["step"] + 1), sampler)
        self.start_step = payload["step"] + 1

    def save_checkpoint(self, step: int) -> Optional[Path]:
        """Rank 0 writes the checkpoint, with every replica's random streams; the others write
        nothing (all replicas call this: they hand over their streams)."""
        streams = distributed.gather_objects(random_states.capture(self.pipeline.datamanager.generator, self.device))
        self.last_saved_step = step
        if not self.is_main:
            return None
        rng = {**streams[0], "replicas": streams} if self.world_size > 1 else streams[0]
        payload = {"step": step, "pipeline": self.pipeline.state_dict(), **self.optimizers.state_dict(),
                   "scalers": self.grad_scaler.state_dict(), "rng": rng}
        began = time.perf_counter()
        path = save_checkpoint(self.checkpoint_dir, step, payload, self.config.save_only_latest_checkpoint)
        self.last_save_seconds = time.perf_counter() - began
        return path

    @property
    def uses_mixed_precision(self) -> bool:
        """Autocast and a GradScaler: asked for, and on CUDA (float16 autocast is a CUDA matter)."""
        return self.config.mixed_precision and self.device.type == "cuda"

    def train_iteration(self, step: int) -> Dict[str, torch.Tensor]:
        """One optimizer step, queued without reading anything back from the device. Returns the
        losses and metrics as device scalars, and "skipped": 1.0 when the loss or a gradient was
        NaN or infinite; then no weight changed (the optimizers skip the update on the device)."""
        for callback in self.callbacks:
            callback.run_callback_at_location(step, TrainingCallbackLocation.BEFORE_TRAIN_ITERATION)
        self.optimizers.zero_grad_all()
        with torch.autocast(device_type=self.device.type, enabled=self.uses_mixed_precision):
            _, losses, metrics = self.pipeline.get_train_loss_dict(step)
            total_loss = sum(losses.values())
        finite = torch.isfinite(total_loss.detach())
        skipped = (~finite).float()
        if self.grad_scaler.is_enabled():
            # the scaler skips a step on non-finite gradients: a NaN loss must give them
            total_loss = total_loss * torch.where(finite, 1.0, float("nan"))
        self.grad_scaler.scale(total_loss).backward()
        logged_loss = total_loss.detach()
        if self.world_size > 1:  # a NaN in any replica's loss or gradients: all of them skip the step together
            skipped, logged_loss = distributed.average_gradients(self.pipeline.parameters(), total_loss)
        elif not self.grad_scaler.is_enabled():  # (the scaler checks the gradients itself)
            skipped = torch.maximum(skipped, non_finite_gradients(self.pipeline.parameters(), skipped.device))
        self.optimizers.optimizer_step_all(skipped, self.grad_scaler if self.grad_scaler.is_enabled() else None)
        if self.grad_scaler.is_enabled():
            self.grad_scaler.update()
        self.optimizers.scheduler_step_all()
        for callback in self.callbacks:
            callback.run_callback_at_location(step, TrainingCallbackLocation.AFTER_TRAIN_ITERATION)
        return {**losses, **metrics, "loss": logged_loss, "skipped": skipped}  # "loss": over all replicas' rays

    def train(self) -> None:
        """Steps from start_step to the last, then the mesh. A stop signal or the time budget ends
        training after a step, saved (engine/early_stop.py)."""
        config = self.config
        bar = progress_bar(range(self.start_step, config.max_num_iterations), "Training", unit="step",
                           initial=self.start_step, total=config.max_num_iterations)
        clock, skipped_steps = StepClock(), SkippedSteps(self.device)
        self.train_started = time.perf_counter()
        values: Dict[str, float] = {}  # the losses of the latest step read
        completed, stop_code = self.start_step - 1, 0  # the last step whose update was queued
        try:
            with DeferredStop(speaks=self.is_main) as signals:
                stop = StopConditions(signals, self.max_runtime_seconds, self.started)
                for step in bar:
                    with self.viewer.training_step() if self.viewer is not None else contextlib.nullcontext():
                        step_values = self.train_iteration(step)
                    skipped_steps.add(step_values.pop("skipped"))
                    completed = step
                    clock.step_done()
                    values = self._after_step(step, step_values, skipped_steps, values, bar, clock)
                    steps_left = config.max_num_iterations - step - 1
                    stop_code = distributed.agree_on_stop(stop.code(clock.seconds_per_step, self.last_save_seconds, steps_left))
                    if stop_code:
                        break
                bar.close()
                if completed >= self.start_step and self.last_saved_step != completed:
                    # a skipped step changed no weight: they are the last good ones
                    self._check_replicas_in_sync(completed)
                    self.save_checkpoint(completed)
        finally:
            if self.viewer is not None:
                self.viewer.stop()
        if stop_code:
            self._stopped(stop_code, completed)
        elif self.is_main:
            self._export_mesh()

    def _after_step(self, step: int, step_values: Dict[str, torch.Tensor], skipped_steps: SkippedSteps,
                    values: Dict[str, float], bar, clock: StepClock) -> Dict[str, float]:
        """Logs, checkpoints, the viewer and evaluations after `step`; returns the latest values read."""
        config = self.config
        rays_per_step = config.pipeline.datamanager.train_num_rays_per_batch * self.world_size
        rays_per_second = rays_per_step * (step + 1 - self.start_step) / max(time.perf_counter() - self.train_started, 1e-9)
        logs = step % config.steps_per_log == 0 or step == config.max_num_iterations - 1
        saves = step > self.start_step and step % config.steps_per_save == 0
        read = self._read_step(step, step_values, skipped_steps) if logs or saves else None
        if read is not None:  # read, and this step updated the weights
            values = read
            bar.set_postfix(loss=f"{values['loss']:.4f}", rays_s=f"{rays_per_second:,.0f}")
            if logs:
                self._log(step, {**values, "rays_per_second": rays_per_second, **self.optimizers.learning_rates()})
            if saves:
                self._check_replicas_in_sync(step)
                self.save_checkpoint(step)
        self._warn_if_slow(clock, step, bar)
        if self.viewer is not None:
            self.viewer.update(step, config.max_num_iterations, values, rays_per_second)
        with self.viewer.exclusive_model() if self.viewer is not None else contextlib.nullcontext():
            self._maybe_evaluate(step)  # switches the model to eval mode: not while the viewer renders
        return values

    def _warn_if_slow(self, clock: StepClock, step: int, bar) -> None:
        """Once, after a few steps: a run that would take more than a day here says so (and names
        the method's faster variant); the viewer shows the same line."""
        if not self.is_main or clock.timed_steps != HINT_AFTER_STEPS:
            return
        config = self.config
        warning = slow_run_warning(clock.seconds_per_step, config.max_num_iterations - step - 1, self.device.type,
                                   config.method_name, config.faster_method)
        if warning is not None:
            bar.write(f"warning: {warning}", file=sys.stderr)
            if self.viewer is not None:
                self.viewer.show_notice(warning)

    def _stopped(self, code: int, completed: int) -> None:
        """After a stop and its save: one line, then 130 / 143 for a signal (raised as the signal's
        exception) or a plain return for the time budget (the mesh waits for the end of the run)."""
        if code != TIME_BUDGET:  # saved and on its way out: a second signal must not kill it mid-exit (Python's
            ignore_stop_signals()  # shutdown puts the default handlers back, which would end it with -15)
        distributed.barrier()  # rank 0 has written the checkpoint before any replica exits
        if self.is_main:
            saved = checkpoint_path(self.checkpoint_dir, completed)
            print(f"Stopped by {describe_stop(code)} after step {completed} of {self.config.max_num_iterations}: "
                  f"saved {saved}; resume with: {resume_command(sys.argv)}", file=sys.stderr)
        if code == exit_status(signal.SIGINT):
            raise KeyboardInterrupt
        if code != TIME_BUDGET:
            raise Terminated

    def _read_step(self, step: int, step_values: Dict[str, torch.Tensor], skipped_steps: SkippedSteps) -> Optional[Dict[str, float]]:
        """The one read from the device in a logged step: its losses and the skipped-step counts.
        Warns of skipped steps and stops when they keep coming, without saving (the checkpoint on
        disk is the last good state). None when this step itself was skipped."""
        names = list(step_values)
        numbers = read_scalars([*step_values.values(), *skipped_steps.tensors()])
        counts = skipped_steps.read_done(numbers[len(names):])
        if counts.since_read:
            print(f"warning: up to step {step}: {counts.since_read} step(s) with a NaN or infinite loss or gradient skipped", file=sys.stderr)
        if counts.longest_run >= self.config.max_bad_steps:
            raise CpastUserError(
                f"training diverged: NaN or infinite loss or gradient {counts.longest_run} steps in a row (up to step {step}); "
                f"the last good checkpoint is kept in {self.checkpoint_dir}"
            )
        return None if counts.in_a_row else dict(zip(names, numbers))

    def _check_replicas_in_sync(self, step: int) -> None:
        """With several processes: all hold the same weights (logged, and checked)."""
        if self.world_size == 1:
            return
        checksums = distributed.replica_checksums(self.pipeline)
        if self.is_main:
            self._log(step, {"replica_weight_checksums": checksums})
        if len(set(checksums)) != 1:
            raise RuntimeError(f"step {step}: the replicas' weights differ (checksums {checksums})")

    def _maybe_evaluate(self, step: int) -> None:
        config = self.config
        if not self.is_main or self.pipeline.datamanager.num_eval_images == 0 or step == 0:
            return
        if config.steps_per_eval_batch and step % config.steps_per_eval_batch == 0:
            _, losses, metrics = self.pipeline.get_eval_loss_dict(step)
            self._log(step, {f"eval/{k}": float(v) for k, v in {**losses, **metrics}.items()})
        if config.steps_per_eval_image and step % config.steps_per_eval_image == 0:
            from cpast_studio.utils.images import save_image_tensor

            metrics, images = self.pipeline.get_eval_image_metrics_and_images(step % self.pipeline.datamanager.num_eval_images)
            for name, image in images.items():
                save_image_tensor(self.base_dir / "eval" / f"{name}-step-{step:09d}.png", image)
            self._log(step, {f"eval_image/{k}": v for k, v in metrics.items()})
        if config.steps_per_eval_all_images and step % config.steps_per_eval_all_images == 0:
            metrics = self.pipeline.get_average_eval_image_metrics()
            self._log(step, {f"eval_all/{k}": v for k, v in metrics.items()})

    def _log(self, step: int, values: Dict[str, float]) -> None:
        if not self.is_main:
            return
        with open(self.base_dir / "metrics.jsonl", "a", encoding="utf-8") as file:
            file.write(json.dumps({"step": step, **values}) + "\n")

    def _export_mesh(self) -> None:
        if self.config.mesh_resolution <= 0 or self.pipeline.model.surface_functions() is None:
            return
        from cpast_studio.exporter.export_mesh import export_surface_mesh

        path = export_surface_mesh(self.pipeline, self.base_dir / "mesh.ply", self.config.mesh_resolution)
        print(f"Mesh written to {path}")


def read_scalars(tensors) -> list:
    """Scalar tensors as floats, in one copy from the device (each float() would wait on its own)."""
    return torch.stack([tensor.detach().float().reshape(()) for tensor in tensors]).tolist()

