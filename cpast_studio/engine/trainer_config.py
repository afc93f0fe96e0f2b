"""TrainerConfig: the whole description of a run, saved as config.yml (torch-free)."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, Dict, Literal, Optional

from cpast_studio.configs.base_config import InstantiateConfig, MachineConfig, Target, ViewerConfig
from cpast_studio.pipelines.base_pipeline_config import VanillaPipelineConfig


@dataclass
class TrainerConfig(InstantiateConfig):
    """A training run: method, data, output layout, schedule and the pipeline."""

    _target: Target = "cpast_studio.engine.trainer:Trainer"
    method_name: Optional[str] = None
    """Name of the method; names the run folder."""
    experiment_name: Optional[str] = None
    """Experiment folder name; defaults to the data folder's name."""
    data: Optional[Path] = None
    """Dataset folder (a COLMAP workspace); sets the dataparser's data."""
    output_dir: Path = Path("outputs")
    """Where runs go: {output_dir}/{experiment_name}/{method_name}/{timestamp}/."""
    timestamp: str = "{timestamp}"
    """Run folder name; '{timestamp}' is replaced by the start time."""
    max_num_iterations: int = 100000
    """Training steps."""
    steps_per_save: int = 1000
    """Checkpoint every this many steps (and at the end)."""
    save_only_latest_checkpoint: bool = True
    """Keep only the newest checkpoint, so long runs do not fill the disk."""
    steps_per_eval_batch: int = 500
    """Evaluate a batch of held-out rays every this many steps (0: never)."""
    steps_per_eval_image: int = 0
    """Render one held-out view every this many steps (0: never)."""
    steps_per_eval_all_images: int = 0
    """Evaluate all held-out views every this many steps (0: never)."""
    steps_per_log: int = 10
    """Append metrics to metrics.jsonl every this many steps."""
    max_bad_steps: int = 5
    """A NaN or infinite loss or gradient skips its step; this many in a row stop training (a run that
    diverged does not recover by itself)."""
    mixed_precision: bool = False
    """Autocast the MLPs to float16 on CUDA (the SDF and its gradient stay float32)."""
    load_dir: Optional[Path] = None
    """Resume from the checkpoints in this folder (a run's nerfstudio_models/)."""
    load_step: Optional[int] = None
    """Step to resume from; the latest when not given."""
    resume: bool = False
    """Continue the newest run of this method on this data under output-dir, in its own folder,
    from its latest checkpoint (a new run when there is none): the same command line serves a
    job's first start and every restart after a preemption."""
    max_runtime: Optional[str] = None
    """Stop training, saved, before this much time has passed since the start (e.g. 3h30m, 90m,
    45s), to end before a scheduler's time limit; --resume continues it. None: no limit."""
    faster_method: Optional[str] = None
    """The method's variant for a CPU, named in the warning when a run would take more than a day."""
    vis: Literal["auto", "viewer", "none"] = "auto"
    """'viewer' serves a live web viewer (viser) during training; 'auto' is viewer when the
    output is a terminal (as nerfstudio) and none in scripts and CI."""
    viewer: ViewerConfig = field(default_factory=ViewerConfig)
    """Web viewer settings."""
    machine: MachineConfig = field(default_factory=MachineConfig)
    """Device and seed."""
    pipeline: VanillaPipelineConfig = field(default_factory=VanillaPipelineConfig)
    """Datamanager + model."""
    optimizers: Dict[str, Any] = field(default_factory=dict)
    """Per parameter group: {'optimizer': ..., 'scheduler': ...}."""
    mesh_resolution: int = 256
    """Marching-cubes resolution of the mesh.ply written when training ends (0: none)."""

    def set_timestamp(self) -> None:
        if self.timestamp == "{timestamp}":
            self.timestamp = datetime.now().strftime("%Y-%m-%d_%H%M%S")

    def get_base_dir(self) -> Path:
        experiment = self.experiment_name or (self.data.name if self.data else "unnamed")
        return Path(self.output_dir) / experiment / (self.method_name or "method") / self.timestamp

    def get_checkpoint_dir(self) -> Path:
        return self.get_base_dir() / "nerfstudio_models"
