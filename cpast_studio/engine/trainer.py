"""Trainer: the training loop, checkpoints, metrics.jsonl and the mesh written at the end."""

from __future__ import annotations

import contextlib
import json
import random
import sys
import time
from pathlib import Path
from typing import Dict, Optional

import numpy as np
import torch

from cpast_studio.engine import distributed
from cpast_studio.engine.callbacks import TrainingCallbackAttributes, TrainingCallbackLocation
from cpast_studio.engine.checkpoints import find_checkpoint, load_checkpoint, save_checkpoint
from cpast_studio.engine.optimizers import Optimizers
from cpast_studio.engine.skipped_steps import SkippedSteps
from cpast_studio.engine.trainer_config import TrainerConfig
from cpast_studio.utils.config_io import save_config
from cpast_studio.utils.errors import CpastUserError
from cpast_studio.utils.progress import progress_bar


def select_device(device_type: str, local_rank: int = 0) -> torch.device:
    """The device of this process; with several processes, GPU number `local_rank`."""
    if device_type == "auto":
        device_type = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device("cuda", local_rank) if device_type == "cuda" else torch.device(device_type)


def seed_everything(seed: int, deterministic: bool) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)
    # CPU index_put_(accumulate=True), the hash grid's backward, adds with float atomics across
    # threads unless deterministic algorithms are on; warn_only keeps CUDA ops without a
    # deterministic version running.
    torch.use_deterministic_algorithms(deterministic, warn_only=True)


class Trainer:
    def __init__(self, config: TrainerConfig):
        self.config = config
        self.rank, self.world_size = distributed.get_rank(), distributed.get_world_size()
        self.is_main = self.rank == 0  # the one process that writes files and talks to the user
        self.device = select_device(config.machine.device_type, distributed.get_local_rank())
        self.base_dir = config.get_base_dir()
        self.checkpoint_dir = config.get_checkpoint_dir()
        self.start_step = 0
        self.step = 0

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
        if "rng" in payload and self.is_main:
            torch.set_rng_state(payload["rng"]["torch"])
            self.pipeline.datamanager.generator.set_state(payload["rng"]["sampler"])
        elif self.world_size > 1:  # the checkpoint holds rank 0's streams: the others start new ones
            seed = self.config.machine.seed + self.rank + 1_000_003 * (payload["step"] + 1)
            torch.manual_seed(seed)
            self.pipeline.datamanager.generator.manual_seed(seed)
        self.start_step = payload["step"] + 1

    def save_checkpoint(self, step: int) -> Optional[Path]:
        """Rank 0 writes the checkpoint; the others write nothing."""
        if not self.is_main:
            return None
        payload = {
            "step": step,
            "pipeline": self.pipeline.state_dict(),
            **self.optimizers.state_dict(),
            "scalers": self.grad_scaler.state_dict(),
            "rng": {"torch": torch.get_rng_state(), "sampler": self.pipeline.datamanager.generator.get_state()},
        }
        return save_checkpoint(self.checkpoint_dir, step, payload, self.config.save_only_latest_checkpoint)

    @property
    def uses_mixed_precision(self) -> bool:
        """Autocast and a GradScaler: asked for, and on CUDA (float16 autocast is a CUDA matter)."""
        return self.config.mixed_precision and self.device.type == "cuda"

    def train_iteration(self, step: int) -> Dict[str, torch.Tensor]:
        """One optimizer step, queued without reading anything back from the device. Returns the
        losses and metrics as device scalars, and "skipped": 1.0 when the loss was NaN or
        infinite; then no weight changed (the optimizers skip the update on the device)."""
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
        if self.world_size > 1:  # a NaN on any replica: all of them skip the step together
            skipped, logged_loss = distributed.average_gradients(self.pipeline.parameters(), total_loss)
        self.optimizers.optimizer_step_all(skipped, self.grad_scaler if self.grad_scaler.is_enabled() else None)
        if self.grad_scaler.is_enabled():
            self.grad_scaler.update()
        self.optimizers.scheduler_step_all()
        for callback in self.callbacks:
            callback.run_callback_at_location(step, TrainingCallbackLocation.AFTER_TRAIN_ITERATION)
        return {**losses, **metrics, "loss": logged_loss, "skipped": skipped}  # "loss": over all replicas' rays

    def train(self) -> None:
        config = self.config
        steps = range(self.start_step, config.max_num_iterations)
        rays_per_step = config.pipeline.datamanager.train_num_rays_per_batch * self.world_size
        bar = progress_bar(steps, "Training", unit="step", initial=self.start_step, total=config.max_num_iterations)
        started = time.perf_counter()
        skipped_steps = SkippedSteps(self.device)
        values: Dict[str, float] = {}  # the losses of the latest step read
        completed = self.start_step - 1  # the last step whose update was queued
        try:
            for step in bar:
                with self.viewer.training_step() if self.viewer is not None else contextlib.nullcontext():
                    step_values = self.train_iteration(step)
                skipped_steps.add(step_values.pop("skipped"))
                completed = step
                elapsed = time.perf_counter() - started
                rays_per_second = rays_per_step * (step + 1 - self.start_step) / max(elapsed, 1e-9)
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
                if self.viewer is not None:
                    self.viewer.update(step, config.max_num_iterations, values, rays_per_second)
                with self.viewer.exclusive_model() if self.viewer is not None else contextlib.nullcontext():
                    self._maybe_evaluate(step)  # switches the model to eval mode: not while the viewer renders
        except KeyboardInterrupt:
            bar.close()
            if completed >= self.start_step:  # a skipped step changed no weight: they are the last good ones
                print(f"Interrupted: saved {self.save_checkpoint(completed)}")
            raise
        finally:
            if self.viewer is not None:
                self.viewer.stop()
        bar.close()
        if completed >= self.start_step:
            self._check_replicas_in_sync(completed)
            self.save_checkpoint(completed)
        if self.is_main:
            self._export_mesh()

    def _read_step(self, step: int, step_values: Dict[str, torch.Tensor], skipped_steps: SkippedSteps) -> Optional[Dict[str, float]]:
        """The one read from the device in a logged step: its losses and the skipped-step counts.
        Warns of skipped steps and stops when they keep coming, without saving (the checkpoint on
        disk is the last good state). None when this step itself was skipped."""
        names = list(step_values)
        numbers = read_scalars([*step_values.values(), *skipped_steps.tensors()])
        counts = skipped_steps.read_done(numbers[len(names):])
        if counts.since_read:
            print(f"warning: up to step {step}: {counts.since_read} step(s) with a NaN or infinite loss skipped", file=sys.stderr)
        if counts.longest_run >= self.config.max_bad_steps:
            raise CpastUserError(
                f"training diverged: NaN or infinite loss {counts.longest_run} steps in a row (up to step {step}); "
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

