"""Masks, dense points (fused.ply + .vis through the dense model's image order), sparse tracks."""

import numpy as np
import pytest
import torch

from colmap_scene import HEIGHT, WIDTH, SceneSpec, build_reconstruction, make_dataset, ply_bytes, vis_bytes, write_model
from cpast_dataparser.colmap_dataparser_config import ColmapDataParserConfig
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.data.image_io import write_image
from cpast_studio.utils.errors import CpastUserError

SPARSE_NAMES = [f"img_{i:03d}.png" for i in range(6)]
DENSE_NAMES = ["img_005.png", "extra_a.png", "img_002.png", "img_000.png", "img_004.png", "extra_b.png", "img_001.png", "img_003.png"]


def parse(root, split="train", **options):
    return ColmapDataParserConfig(data=root, **options).setup().get_dataparser_outputs(split)


def test_masks_found_under_both_names(tmp_path):
    root, *_ = make_dataset(tmp_path)
    write_image(root / "masks" / "img_001.png.png", np.full((HEIGHT, WIDTH), 255, np.uint8))  # COLMAP's name
    write_image(root / "masks" / "img_004.png", np.full((HEIGHT, WIDTH), 255, np.uint8))  # stem name
    masks = parse(root).mask_filenames
    assert [None if m is None else m.name for m in masks] == [None, "img_001.png.png", None, None, "img_004.png", None]


def test_colmap_mask_name_wins_over_stem_and_subfolders_work(tmp_path):
    spec = SceneSpec(num_images=2, names=["north/a.jpg", "south/b.jpg"])
    root, *_ = make_dataset(tmp_path, spec)
    write_image(root / "masks" / "north" / "a.jpg.png", np.ones((HEIGHT, WIDTH), np.uint8))
    write_image(root / "masks" / "north" / "a.png", np.ones((HEIGHT, WIDTH), np.uint8))
    write_image(root / "masks" / "south" / "b.png", np.ones((HEIGHT, WIDTH), np.uint8))
    masks = parse(root, masks_path="masks").mask_filenames
    assert masks == [root / "masks" / "north" / "a.jpg.png", root / "masks" / "south" / "b.png"]


def test_masks_of_images_not_in_the_model_are_ignored_with_a_warning(tmp_path, capsys):
    root, *_ = make_dataset(tmp_path)
    write_image(root / "masks" / "img_001.png.png", np.full((HEIGHT, WIDTH), 255, np.uint8))
    write_image(root / "masks" / "unregistered photo é.jpg.png", np.full((HEIGHT // 2, WIDTH), 255, np.uint8))
    masks = parse(root).mask_filenames
    assert [m.name for m in masks if m is not None] == ["img_001.png.png"]
    warning = next(line for line in capsys.readouterr().err.splitlines() if line.startswith("warning:"))  # (progress bars beside it)
    assert warning == f"warning: {root / 'masks'}: 1 mask(s) for no image of the COLMAP model, ignored (e.g. unregistered photo é.jpg.png)"


def test_mask_of_wrong_shape(tmp_path):
    root, *_ = make_dataset(tmp_path)
    write_image(root / "masks" / "img_001.png.png", np.ones((10, 50), np.uint8))
    with pytest.raises(CpastUserError, match="img_001.png.png.*mask"):
        parse(root)


def write_dense(root, visible, positions):
    reconstruction, _, _ = build_reconstruction(SceneSpec(num_images=len(DENSE_NAMES), names=DENSE_NAMES))
    write_model(reconstruction, root / "dense" / "sparse")
    (root / "dense" / "fused.ply").write_bytes(ply_bytes(positions, np.full((len(positions), 3), 9, np.uint8)))
    (root / "dense" / "fused.ply.vis").write_bytes(vis_bytes(visible))


@pytest.mark.parametrize("split", ["train", "val"])
def test_dense_points_follow_the_dense_models_image_order(tmp_path, split):
    root, *_ = make_dataset(tmp_path)
    rng = np.random.default_rng(3)
    positions = rng.normal(0, 1, (40, 3)).astype(np.float32).astype(np.float64)
    visible = [sorted(rng.choice(len(DENSE_NAMES), size=int(rng.integers(0, 5)), replace=False).tolist()) for _ in positions]
    write_dense(root, visible, positions)
    outputs = parse(root, split, eval_every_n=2)
    dense = outputs.metadata[MetadataKey.DENSE_POINTS]
    assert dense.num_images == len(outputs.image_filenames)
    for position, path in enumerate(outputs.image_filenames):
        dense_index = DENSE_NAMES.index(path.name)
        expected = [p for p, images in enumerate(visible) if dense_index in images]
        assert dense.indices_visible_from(position).tolist() == expected
    np.testing.assert_allclose(dense.positions.numpy(), outputs.world_to_normalized(positions), atol=1e-5)
    assert dense.positions.dtype == torch.float32 and dense.colors.dtype == torch.uint8


def test_dense_points_use_the_sparse_model_without_dense_sparse(tmp_path):
    root, *_ = make_dataset(tmp_path)
    (root / "dense").mkdir()
    (root / "dense" / "fused.ply").write_bytes(ply_bytes(np.zeros((2, 3)), np.zeros((2, 3), np.uint8)))
    (root / "dense" / "fused.ply.vis").write_bytes(vis_bytes([[0, 5], [3]]))
    dense = parse(root).metadata[MetadataKey.DENSE_POINTS]
    assert [dense.indices_visible_from(i).tolist() for i in range(6)] == [[0], [], [], [1], [], [0]]


def test_dense_index_beyond_the_dense_model(tmp_path):
    root, *_ = make_dataset(tmp_path)
    write_dense(root, [[0, 8]], np.zeros((1, 3)))
    with pytest.raises(CpastUserError, match="fused.ply.vis.*out of range"):
        parse(root)


def test_missing_vis_file(tmp_path):
    root, *_ = make_dataset(tmp_path)
    write_dense(root, [[0]], np.zeros((1, 3)))
    (root / "dense" / "fused.ply.vis").unlink()
    with pytest.raises(CpastUserError, match="fused.ply.vis"):
        parse(root)


def test_no_fused_ply_means_no_dense_points(tmp_path):
    root, *_ = make_dataset(tmp_path)
    assert MetadataKey.DENSE_POINTS not in parse(root).metadata


def test_sparse_points_follow_the_tracks(tmp_path):
    spec = SceneSpec(num_images=5, image_ids=[10, 3, 7, 1, 5])
    root, reconstruction, points, _ = make_dataset(tmp_path, spec)
    outputs = parse(root, "val", eval_image_names=["img_001.png", "img_004.png"])
    sparse = outputs.metadata[MetadataKey.SPARSE_POINTS]
    point_ids = sorted(reconstruction.points3D)  # the parser orders points by point3D_id
    for position, path in enumerate(outputs.image_filenames):
        image_id = next(i for i, image in reconstruction.images.items() if image.name == path.name)
        seen = {p for p, point_id in enumerate(point_ids) if image_id in [e.image_id for e in reconstruction.points3D[point_id].track.elements]}
        indices = sparse.indices_visible_from(position).tolist()
        assert set(indices) == seen and indices == sorted(indices)
    world = np.array([reconstruction.points3D[i].xyz for i in point_ids])
    np.testing.assert_allclose(sparse.positions.numpy(), outputs.world_to_normalized(world), atol=1e-5)
    assert sparse.colors[0].tolist() == list(reconstruction.points3D[point_ids[0]].color)
