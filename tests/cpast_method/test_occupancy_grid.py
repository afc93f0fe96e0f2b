"""The occupancy grid: seeding from points, refresh from an SDF, samples only in occupied cells,
and a short training of cpast-fast with it on the demo scene."""

import json
import math
from pathlib import Path

import cv2  # noqa: F401  (before anything imports pycolmap)
import pytest
import torch
import tyro

from cpast_method.model_components.occupancy_grid import OccupancyGrid
from cpast_studio.cameras.rays import RayBundle
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.data.point_cloud import VisiblePointCloud
from cpast_studio.data.scene_box import SceneBox
from cpast_studio.engine.callbacks import TrainingCallbackLocation
from cpast_studio.plugins.registry import discover_methods

DEMO = Path(__file__).resolve().parents[2] / "examples" / "theater"
RADIUS = 0.5


def sphere_sdf(positions):  # [n, 3] -> [n, 1]
    return positions.norm(dim=-1, keepdim=True) - RADIUS


def rays_towards_the_center(count, seed=0):
    """Rays from a sphere of radius 3 aimed at random points within 0.3 (per axis) of the center:
    all cross the sphere of radius RADIUS."""
    generator = torch.Generator().manual_seed(seed)
    origins = torch.nn.functional.normalize(torch.randn(count, 3, generator=generator), dim=-1) * 3.0
    targets = (torch.rand(count, 3, generator=generator) - 0.5) * 0.6
    directions = torch.nn.functional.normalize(targets - origins, dim=-1)
    nears, fars = SceneBox(torch.tensor([[-1.0] * 3, [1.0] * 3])).near_far_in_sphere(origins, directions)
    return origins, directions, nears, fars


def occupied_at(grid, positions):  # [n, 3] -> [n] bool
    return grid.occupied.reshape(-1)[grid.cell_indices(positions)]


def test_seeding_marks_the_cells_around_the_points_and_not_the_empty_ones():
    grid = OccupancyGrid(resolution=16, bound=1.0)
    points = torch.tensor([[0.31, -0.2, 0.55], [-0.7, 0.4, -0.1], [3.0, 0.0, 0.0]])  # the last is outside the cube
    grid.seed(points)
    assert int(grid.seeded.sum()) == 2 * 27  # each point's cell and its 26 neighbours
    cell = grid.cell_size
    for point in points[:2]:
        for offset in (torch.zeros(3), torch.tensor([cell, 0.0, 0.0]), torch.tensor([-cell, cell, -cell])):
            assert grid.seeded.reshape(-1)[grid.cell_indices((point + offset)[None])].item()
        assert not grid.seeded.reshape(-1)[grid.cell_indices((point + torch.tensor([0.0, 0.0, 2.5 * cell]))[None])].item()
    assert grid.occupied.all()  # seeds alone skip nothing: sampling changes at the first refresh


def test_refresh_from_a_sphere_keeps_a_shell_around_the_surface_and_the_seeds():
    grid = OccupancyGrid(resolution=32, bound=1.0)
    seed = torch.tensor([[0.0, 0.0, 0.0]])
    grid.seed(seed)
    grid.refresh(sphere_sdf, threshold=1.0)
    generator = torch.Generator().manual_seed(0)
    on_surface = torch.nn.functional.normalize(torch.randn(2000, 3, generator=generator), dim=-1) * RADIUS
    assert occupied_at(grid, on_surface).all()
    diagonal = math.sqrt(3.0) * grid.cell_size
    centers = grid.cell_centers()
    distance = (centers.norm(dim=-1) - RADIUS).abs()
    occupied = grid.occupied.reshape(-1)
    from_sdf = occupied & ~grid.seeded.reshape(-1)
    assert not from_sdf[distance > diagonal + diagonal].any()  # the shell: threshold, then one cell of dilation
    assert occupied_at(grid, seed).all()  # the seed at the center, far inside, stays
    assert not occupied_at(grid, torch.tensor([[0.2, 0.0, 0.0], [0.0, 0.9, 0.0], [0.95, 0.95, 0.95]])).any()
    assert 0.05 < occupied.float().mean() < 0.3


@pytest.mark.parametrize("perturb", [False, True])
def test_samples_lie_in_occupied_cells_and_in_the_ray_range(perturb):
    grid = OccupancyGrid(resolution=32, bound=1.0)
    grid.refresh(sphere_sdf, threshold=1.0)
    origins, directions, nears, fars = rays_towards_the_center(200)
    torch.manual_seed(0)
    z_vals, spacing = grid.sample_distances(origins, directions, nears, fars, 24, perturb)
    positions = origins[:, None] + directions[:, None] * z_vals[..., None]  # [r, s, 3]
    assert occupied_at(grid, positions.reshape(-1, 3)).all()
    assert (z_vals >= nears).all() and (z_vals <= fars).all()
    assert (z_vals[:, 1:] >= z_vals[:, :-1]).all()
    # Every ray here meets the shell: its samples are denser than spread over the whole chord.
    assert (spacing < 0.8 * (fars - nears) / 24).all()
    assert ((z_vals[:, 1:] - z_vals[:, :-1]).max(dim=-1).values > 4 * spacing[:, 0]).any()  # some skip the inside


def test_a_ray_that_meets_no_occupied_cell_gets_the_full_range():
    grid = OccupancyGrid(resolution=16, bound=1.0)
    grid.refresh(lambda positions: torch.full((positions.shape[0], 1), 5.0), threshold=1.0)
    assert not grid.occupied.any()
    origins, directions, nears, fars = rays_towards_the_center(10)
    z_vals, spacing = grid.sample_distances(origins, directions, nears, fars, 8, perturb=False)
    expected = nears + (fars - nears) * (torch.arange(8) + 0.5) / 8
    assert torch.allclose(z_vals, expected, atol=1e-5)
    assert torch.allclose(spacing, (fars - nears) / 8)


def sphere_model():
    """cpast-fast with the grid, at its initial SDF (a sphere of radius 0.5), made sharp, seeded with points on it."""
    config = discover_methods()["cpast-fast"].config.pipeline.model
    config.occupancy_grid = True
    config.sdf_field.init_variance = 0.6  # s = 400: a thin surface, as after some training
    generator = torch.Generator().manual_seed(1)
    points = torch.nn.functional.normalize(torch.randn(50, 3, generator=generator), dim=-1) * 0.5
    cloud = VisiblePointCloud.from_lists(points.numpy(), torch.zeros(50, 3, dtype=torch.uint8).numpy(), [range(50)])
    cameras = torch.eye(3, 4)[None].clone()  # what the pipeline adds, for the free-space loss: a camera at (0, 0, -2)
    cameras[0, 2, 3] = -2.0
    metadata = {MetadataKey.DENSE_POINTS: cloud, MetadataKey.SPARSE_POINTS: cloud, MetadataKey.CAMERA_TO_WORLDS: cameras}
    return config.setup(scene_box=SceneBox(torch.tensor([[-1.0] * 3, [1.0] * 3])), num_train_data=1, metadata=metadata).eval()


def test_skipping_empty_space_renders_the_same_surface_with_denser_samples():
    model = sphere_model()
    origins, directions, nears, fars = rays_towards_the_center(64)
    rays = RayBundle(origins, directions, torch.zeros(64, 1, dtype=torch.long))
    everywhere = model(rays)  # before the first refresh every cell is occupied
    model.get_training_callbacks(None)[-1].run_callback_at_location(model.config.occupancy_grid_warmup, TrainingCallbackLocation.BEFORE_TRAIN_ITERATION)
    assert not model.occupancy_grid.occupied.all()
    skipping = model(rays)
    assert torch.allclose(skipping["depth"], everywhere["depth"], atol=0.01)
    assert torch.allclose(skipping["accumulation"], everywhere["accumulation"], atol=0.02)
    samples, _ = model._sample(rays, nears, fars)
    gaps = samples.starts[:, 1:, 0] - samples.ends[:, :-1, 0]
    assert (gaps > 0.1).any(dim=-1).float().mean() > 0.9  # the inside of the sphere is skipped


def test_the_grid_is_on_for_the_paper_sized_methods_and_a_flag_for_the_fast_ones():
    methods = discover_methods()
    for name in ("neus-w", "cpast"):
        assert methods[name].config.pipeline.model.occupancy_grid, name
    for name in ("neus-w-fast", "cpast-fast"):  # measured slightly worse there (see neus_w_methods.py)
        assert not methods[name].config.pipeline.model.occupancy_grid, name


@pytest.mark.slow  # a training run: not in the fast subset
def test_a_short_cpast_fast_training_with_the_grid_runs_and_saves_it(tmp_path):
    from cpast_studio.engine.checkpoints import find_checkpoint, load_checkpoint
    from cpast_studio.scripts.train import train

    spec = discover_methods()["cpast-fast"]
    flags = [
        "--data", str(DEMO), "--output-dir", str(tmp_path), "--timestamp", "r", "--max-num-iterations", "3",
        "--mesh-resolution", "0", "--steps-per-eval-batch", "0", "--steps-per-log", "1",
        "--pipeline.datamanager.train-num-rays-per-batch", "64", "--pipeline.datamanager.dataparser.max-image-size", "48",
        "--pipeline.model.num-samples", "16", "--pipeline.model.num-importance", "8", "--pipeline.model.num-upsample-steps", "1",
        "--pipeline.model.num-background-samples", "4", "--pipeline.model.occupancy-grid", "--pipeline.model.occupancy-grid-resolution", "16",
        "--pipeline.model.occupancy-grid-warmup", "1", "--pipeline.model.occupancy-grid-refresh-every", "1",
    ]
    config = tyro.cli(type(spec.config), default=spec.config, args=flags)
    train(config)
    run_dir = config.get_base_dir()
    losses = [json.loads(line)["loss"] for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert len(losses) == 3 and all(math.isfinite(loss) for loss in losses)
    state = load_checkpoint(find_checkpoint(run_dir / "nerfstudio_models", None), "cpu")["pipeline"]
    (occupied,) = [value for key, value in state.items() if key.endswith("occupancy_grid.occupied")]
    assert 0 < int(occupied.sum()) < occupied.numel()  # refreshed: some cells skipped, some kept
