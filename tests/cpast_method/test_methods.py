"""The registered methods, and the losses switched on in each SDF method by flags alone."""

import pytest
import torch
import tyro

from cpast_method.losses.free_space_loss import FreeSpaceSDFLoss
from cpast_method.losses.geometry_loss import PointCloudSDFLoss
from cpast_studio.cameras.rays import APPEARANCE_INDEX, RayBundle
from cpast_studio.data.batch import BatchKey
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.data.point_cloud import VisiblePointCloud
from cpast_studio.data.scene_box import SceneBox
from cpast_studio.plugins.registry import discover_dataparsers, discover_methods
from cpast_studio.utils.errors import CpastUserError
from cpast_studio.testing.host_reads import HostReads

SDF_METHODS = ["neus", "neus-facto", "neus-w", "neus-w-fast"]


def test_methods_and_dataparser_are_discovered_through_entry_points():
    methods = discover_methods()
    assert {"cpast", "cpast-fast", "neus", "neus-facto", "neus-w", "neus-w-fast"} <= set(methods)
    assert "cpast-colmap" in discover_dataparsers()


def test_each_discovery_gives_its_own_copy_of_a_methods_config():
    changed = discover_methods()["neus-w-fast"].config
    changed.pipeline.model.color_loss = "luminance"
    assert discover_methods()["neus-w-fast"].config.pipeline.model.color_loss == "rgb"


def test_cpast_has_the_papers_settings():
    config = discover_methods()["cpast"].config
    model = config.pipeline.model
    assert (model.sdf_field.num_layers, model.sdf_field.hidden_dim) == (8, 512)
    assert (model.sdf_field.num_layers_color, model.sdf_field.hidden_dim_color) == (4, 256)
    assert config.max_num_iterations == 100_000
    assert config.pipeline.datamanager.train_num_rays_per_batch == 2048
    assert (model.geometry_loss, model.geometry_loss_mult, model.color_loss) == ("dense", 0.1, "luminance")
    assert model.geometry_loss_points_from == "one-image"  # the paper's draw
    fast_config = discover_methods()["cpast-fast"].config
    fast = fast_config.pipeline.model
    assert (fast.geometry_loss, fast.geometry_loss_mult, fast.color_loss, fast.sdf_field.encoding) == ("dense", 0.5, "luminance", "hash")
    assert fast.geometry_loss_points_from == "batch"  # steadier on a short run
    assert (model.free_space_loss_mult, fast.free_space_loss_mult) == (0.0, 0.25)  # the paper has no free-space loss
    # its longer run stretches the schedules with it
    assert (fast_config.max_num_iterations, fast.cos_anneal_end) == (1200, 300)
    assert {group["scheduler"].max_steps for group in fast_config.optimizers.values()} == {1200}
    for name in ("cpast", "cpast-fast"):  # chroma of the surface alone; color photos' rays at their natural share
        method = discover_methods()[name].config.pipeline
        assert (method.model.sdf_field.color_output, method.model.sdf_field.chroma_sees_appearance) == ("luminance_chroma", False)
        assert method.datamanager.color_ray_share == 0.0
    assert discover_methods()["neus-w-fast"].config.pipeline.datamanager.color_ray_share == 0.0


def _model_from_flags(method, flags, metadata):
    spec = discover_methods()[method]
    config = tyro.cli(type(spec.config), default=spec.config, args=flags)
    model_config = config.pipeline.model
    if model_config.sdf_field.encoding == "frequency":  # keep the paper-sized MLPs small in tests
        model_config.sdf_field.num_layers, model_config.sdf_field.hidden_dim = 3, 32
        model_config.sdf_field.skip_layers = ()
    model_config.num_samples = model_config.num_importance = 8
    model_config.num_proposal_samples = (16, 8)
    return model_config.setup(scene_box=SceneBox(torch.tensor([[-1.0] * 3, [1.0] * 3])), num_train_data=2, metadata=metadata)


def _metadata():
    cloud = VisiblePointCloud.from_lists(torch.rand(20, 3).numpy() - 0.5, torch.zeros(20, 3, dtype=torch.uint8).numpy(), [range(10), range(10, 20)])
    cameras = torch.eye(3, 4).repeat(2, 1, 1)
    cameras[:, 2, 3] = torch.tensor([-2.0, 2.0])  # centres (0, 0, -2) and (0, 0, 2)
    return {MetadataKey.DENSE_POINTS: cloud, MetadataKey.SPARSE_POINTS: cloud, MetadataKey.CAMERA_TO_WORLDS: cameras}


def _losses(model):
    torch.manual_seed(0)
    origins = torch.tensor([[0.0, 0.0, -2.0]]).repeat(4, 1)
    rays = RayBundle(origins, torch.tensor([[0.0, 0.0, 1.0]]).repeat(4, 1), torch.tensor([[0], [1], [0], [1]]))
    batch = {BatchKey.IMAGE: torch.rand(4, 3), BatchKey.IS_GRAY: torch.tensor([True, False, True, True]), BatchKey.IMAGE_INDEX: rays.camera_indices[:, 0]}
    model.train()
    return model.get_loss_dict(model(rays), batch)


@pytest.mark.parametrize("method", SDF_METHODS)
def test_both_losses_plug_into_every_sdf_method_by_flags(method):
    flags = ["--pipeline.model.geometry-loss", "dense", "--pipeline.model.color-loss", "luminance",
             "--pipeline.model.free-space-loss-mult", "0.5"]
    model = _model_from_flags(method, flags, _metadata())
    assert isinstance(model.geometry_loss, PointCloudSDFLoss) and isinstance(model.free_space_loss, FreeSpaceSDFLoss)
    losses = _losses(model)
    assert {"rgb_loss", "eikonal_loss", "geometry_loss", "free_space_loss"} <= set(losses)
    assert model.config.color_loss == "luminance"
    sdf_weights = list(model.field.sdf_network.parameters())
    for name in ("geometry_loss", "free_space_loss"):  # each of them reaches the SDF network's weights
        gradients = torch.autograd.grad(losses[name], sdf_weights, retain_graph=True, allow_unused=True)
        assert any(g is not None and g.abs().sum() > 0 for g in gradients), name


@pytest.mark.parametrize("method", SDF_METHODS)
def test_losses_are_off_unless_asked(method):
    model = _model_from_flags(method, [], _metadata())
    assert model.geometry_loss is None and model.free_space_loss is None
    assert not {"geometry_loss", "free_space_loss"} & set(_losses(model))


def test_free_space_loss_without_a_geometry_loss_is_a_clear_error():
    with pytest.raises(CpastUserError, match="free-space-loss-mult needs --pipeline.model.geometry-loss sparse or dense"):
        _model_from_flags("neus-w-fast", ["--pipeline.model.free-space-loss-mult", "0.5"], _metadata())


def test_dense_geometry_loss_without_dense_points_falls_back_to_the_sparse_points_with_a_warning(capsys):
    sparse = _metadata()[MetadataKey.SPARSE_POINTS]
    metadata = {MetadataKey.SPARSE_POINTS: sparse, MetadataKey.DENSE_POINTS_PATH: "theater/dense/fused.ply",
                MetadataKey.CAMERA_TO_WORLDS: _metadata()[MetadataKey.CAMERA_TO_WORLDS]}
    model = _model_from_flags("cpast-fast", [], metadata)
    assert model.config.geometry_loss == "dense" and model.geometry_loss.points is sparse
    assert model.free_space_loss.positions is sparse.positions  # it carves in front of the same points
    warning = capsys.readouterr().err.strip()
    assert warning.startswith("warning: theater/dense/fused.ply: not found; the sparse SfM points stand in for the dense ones")
    assert "geometry_loss" in _losses(model)
    _model_from_flags("cpast-fast", [], _metadata())
    assert capsys.readouterr().err == ""  # with dense points: no warning


def test_rendering_uses_the_average_appearance_unless_rays_name_a_photo():
    model = _model_from_flags("neus-w-fast", [], _metadata()).eval()
    weight = model.field.appearance_embedding.weight
    with torch.no_grad():  # photo 0 at +1, photo 1 at -0.5: the average embedding is 0.25
        weight.copy_(torch.tensor([[1.0], [-0.5]]).expand_as(weight))

    def render(**metadata):
        rays = RayBundle(torch.tensor([[0.0, 0.0, -2.0]]).repeat(4, 1), torch.tensor([[0.0, 0.0, 1.0]]).repeat(4, 1),
                         torch.zeros(4, 1, dtype=torch.long), metadata=metadata)
        with torch.no_grad():
            return model(rays)["rgb"]

    average = render()
    first = render(**{APPEARANCE_INDEX: torch.zeros(4, dtype=torch.long)})
    second = render(**{APPEARANCE_INDEX: torch.ones(4, dtype=torch.long)})
    assert not torch.allclose(first, second)
    assert not torch.allclose(average, first) and not torch.allclose(average, second)
    with torch.no_grad():  # both photos at the average: photo 0's rendering is the average one
        weight.copy_(torch.full_like(weight, 0.25))
    assert torch.allclose(render(**{APPEARANCE_INDEX: torch.zeros(4, dtype=torch.long)}), average)


@pytest.mark.parametrize("method", [*SDF_METHODS, "cpast", "cpast-fast"])
def test_a_training_step_reads_no_value_back_from_the_device(method):
    """On CUDA each host read would make the step wait for the GPU (issue 4: no sync in the step)."""
    flags = ["--pipeline.model.geometry-loss", "dense", "--pipeline.model.free-space-loss-mult", "0.5"]
    model = _model_from_flags(method, flags, _metadata())
    with HostReads() as reads:
        sum(_losses(model).values()).backward()
    assert not reads.places, dict(reads.places)


def test_the_host_read_finder_sees_item_and_masks():
    values = torch.tensor([1.0, -2.0, 3.0])
    with HostReads() as reads:
        float(values.sum())
        values[values > 0].sum()
    assert sorted(op for op, _ in reads.places) == ["_local_scalar_dense", "index"]


@pytest.mark.parametrize("method", SDF_METHODS + ["cpast-fast"])
def test_camera_optimizer_refines_training_poses_by_flags_alone(method):
    metadata = _metadata()
    assert "camera_opt" not in _model_from_flags(method, [], metadata).get_param_groups()  # off unless asked
    model = _model_from_flags(method, ["--pipeline.model.camera-optimizer.mode", "SO3xR3",
                                       "--pipeline.model.camera-optimizer.optimize-focal"], metadata)
    camera_parameters = model.get_param_groups()["camera_opt"]
    assert {tuple(p.shape) for p in camera_parameters} == {(2, 6), (2,)}
    assert "camera_opt" in discover_methods()[method].config.optimizers  # a flag is enough: its optimizer is there
    losses = _losses(model)
    assert "camera_opt_regularizer" in losses
    gradient = torch.autograd.grad(losses["rgb_loss"], model.camera_optimizer.pose_adjustment)[0]
    assert gradient.abs().sum() > 0  # the photometric loss reaches the poses
    with torch.no_grad():
        model.camera_optimizer.pose_adjustment[:, 3:] = 0.3
    rays = RayBundle(torch.tensor([[0.0, 0.0, -2.0]]), torch.tensor([[0.0, 0.0, 1.0]]), torch.zeros(1, 1, dtype=torch.long))
    model.eval()  # rendering keeps the given poses (eval photos have no correction)
    with torch.no_grad():
        rendered = model(rays)["depth"]
    model.camera_optimizer.enabled = False
    with torch.no_grad():
        assert torch.equal(model(rays)["depth"], rendered)
