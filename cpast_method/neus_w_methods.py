"""The NeuS-W methods: `neus-w` (the paper's baseline, GPU-sized), `neus-w-fast` (hash grid,
small MLPs: trains on a CPU in minutes), plain `neus` (the same without appearance embeddings)
and `neus-facto` (proposal-network sampling, as SDFStudio's)."""

from __future__ import annotations

from cpast_dataparser.colmap_dataparser_config import ColmapDataParserConfig
from cpast_method.fields.sdf_field_config import SDFFieldConfig
from cpast_method.models.neus_w_config import NeuSWModelConfig
from cpast_studio.data.datamanager_config import VanillaDataManagerConfig
from cpast_studio.engine.optimizers import AdamOptimizerConfig
from cpast_studio.engine.schedulers import CosineDecaySchedulerConfig
from cpast_studio.engine.trainer_config import TrainerConfig
from cpast_studio.pipelines.base_pipeline_config import VanillaPipelineConfig
from cpast_studio.plugins.registry import MethodSpecification


def adam_with_warm_up(lr: float, max_steps: int, warm_up_end: int) -> dict:
    """Adam with NeuS's warm-up + cosine schedule: one parameter group's optimizer."""
    return {
        "optimizer": AdamOptimizerConfig(lr=lr),
        "scheduler": CosineDecaySchedulerConfig(warm_up_end=warm_up_end, max_steps=max_steps),
    }


def neus_optimizers(lr: float, max_steps: int, warm_up_end: int, groups=("fields", "field_background")) -> dict:
    """adam_with_warm_up for each parameter group."""
    return {group: adam_with_warm_up(lr, max_steps, warm_up_end) for group in groups}


def neus_w_trainer_config(method_name: str = "neus-w", faster_method: str = "neus-w-fast") -> TrainerConfig:
    """The paper's sizes: 8 x 512 SDF MLP, 4 x 256 color MLP, 2048 rays, 100k steps (GPU)."""
    max_steps = 100_000
    return TrainerConfig(
        method_name=method_name,
        faster_method=faster_method,
        max_num_iterations=max_steps,
        steps_per_save=5000,
        mesh_resolution=512,
        pipeline=VanillaPipelineConfig(
            datamanager=VanillaDataManagerConfig(
                dataparser=ColmapDataParserConfig(), train_num_rays_per_batch=2048, eval_num_rays_per_batch=1024
            ),
            model=NeuSWModelConfig(sdf_field=SDFFieldConfig(), occupancy_grid=True),
        ),
        optimizers={
            **neus_optimizers(lr=5e-4, max_steps=max_steps, warm_up_end=5000),
            # Pose corrections (--pipeline.model.camera-optimizer.mode SO3xR3) at nerfstudio's lr, warmed up
            # longer than the fields: a pose gradient means something only once a surface is there.
            "camera_opt": adam_with_warm_up(lr=6e-4, max_steps=max_steps, warm_up_end=10_000),
        },
    )


def neus_w_fast_trainer_config(method_name: str = "neus-w-fast", max_steps: int = 600) -> TrainerConfig:
    """The same model on a hash grid with small MLPs and fewer samples: minutes on 2 CPU cores
    (~0.3 s a step at 512 rays: 600 steps in about 3 minutes)."""
    return TrainerConfig(
        method_name=method_name,
        max_num_iterations=max_steps,
        steps_per_save=200,
        steps_per_eval_batch=200,
        mesh_resolution=192,
        pipeline=VanillaPipelineConfig(
            datamanager=VanillaDataManagerConfig(
                dataparser=ColmapDataParserConfig(max_image_size=320),
                train_num_rays_per_batch=512,
                eval_num_rays_per_batch=512,
            ),
            model=NeuSWModelConfig(
                sdf_field=SDFFieldConfig(
                    encoding="hash",
                    num_layers=2,
                    hidden_dim=64,
                    skip_layers=(),
                    geometric_feature_dim=15,
                    num_layers_color=2,
                    hidden_dim_color=64,
                    appearance_embedding_dim=16,
                    hash_num_levels=12,
                    hash_log2_size=17,
                    hash_max_resolution=512,
                ),
                num_samples=32,
                num_importance=32,
                num_upsample_steps=2,
                num_background_samples=16,
                # Off: no better on the demo (docs/cpast_fast_defaults.md). Its sizes when switched
                # on: a cell the spacing of 32 samples, refreshed from the end of the warm-up.
                occupancy_grid=False,
                occupancy_grid_resolution=64,
                occupancy_grid_warmup=50,
                occupancy_grid_refresh_every=50,
                background_hidden_dim=64,
                background_num_layers=2,
                cos_anneal_end=max_steps // 4,
                eval_num_rays_per_chunk=2048,
            ),
        ),
        optimizers={
            **neus_optimizers(lr=1e-2, max_steps=max_steps, warm_up_end=50),
            # A degree is 0.017 rad: at 1e-3 a step, a few hundred steps cover the SfM poses' errors.
            "camera_opt": adam_with_warm_up(lr=1e-3, max_steps=max_steps, warm_up_end=max_steps // 6),
        },
    )


def neus_trainer_config(method_name: str = "neus") -> TrainerConfig:
    """Plain NeuS: one appearance for all photos (no per-image embedding), CPU-sized."""
    config = neus_w_fast_trainer_config(method_name)
    config.pipeline.model.sdf_field.appearance_embedding_dim = 0
    return config


def neus_facto_trainer_config(method_name: str = "neus-facto") -> TrainerConfig:
    """neus-facto (SDFStudio): proposal networks pick the samples, so the SDF sees only 32 a ray."""
    config = neus_w_fast_trainer_config(method_name)
    model = config.pipeline.model
    model.sampler, model.num_proposal_samples, model.num_samples = "proposal", (64, 32), 32
    config.optimizers.update(neus_optimizers(lr=1e-2, max_steps=config.max_num_iterations, warm_up_end=50, groups=("proposal_networks",)))
    return config


neus_facto = MethodSpecification(
    config=neus_facto_trainer_config(), description="neus-facto: NeuS-W with proposal-network sampling (as SDFStudio), CPU-sized."
)
neus = MethodSpecification(config=neus_trainer_config(), description="NeuS (no per-image appearance) on a hash grid: CPU-sized.")
neus_w = MethodSpecification(
    config=neus_w_trainer_config(), description="NeuS-W (NeuralRecon-W), the paper's baseline: paper-sized MLPs (GPU)."
)
neus_w_fast = MethodSpecification(
    config=neus_w_fast_trainer_config(), description="NeuS-W on a hash grid with small MLPs: minutes on a CPU."
)
