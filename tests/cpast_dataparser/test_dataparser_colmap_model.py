"""Reading COLMAP models: text == binary, camera models, model search, image order, errors."""

import shutil

import numpy as np
import pytest
import torch

from colmap_scene import CAMERA_PARAMS, HEIGHT, WIDTH, SceneSpec, build_reconstruction, make_dataset, write_model, write_photos
from cpast_dataparser.colmap_dataparser_config import ColmapDataParserConfig
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.utils.errors import CpastUserError


def parse(root, split="train", **options):
    return ColmapDataParserConfig(data=root, **options).setup().get_dataparser_outputs(split)


def test_text_and_binary_models_give_identical_outputs(tmp_path):
    reconstruction, _, _ = build_reconstruction(SceneSpec())
    for name, binary in (("bin", True), ("txt", False)):
        write_model(reconstruction, tmp_path / name / "sparse" / "0", binary)
        write_photos(reconstruction, tmp_path / name / "images")
    from_binary, from_text = parse(tmp_path / "bin"), parse(tmp_path / "txt")
    for field in from_binary.cameras.__dataclass_fields__:
        torch.testing.assert_close(getattr(from_binary.cameras, field), getattr(from_text.cameras, field))
    torch.testing.assert_close(from_binary.dataparser_transform, from_text.dataparser_transform)
    assert from_binary.dataparser_scale == pytest.approx(from_text.dataparser_scale)
    sparse_binary, sparse_text = from_binary.metadata[MetadataKey.SPARSE_POINTS], from_text.metadata[MetadataKey.SPARSE_POINTS]
    torch.testing.assert_close(sparse_binary.positions, sparse_text.positions)
    assert torch.equal(sparse_binary.offsets, sparse_text.offsets)


@pytest.mark.parametrize("model", list(CAMERA_PARAMS))
def test_camera_models_map_to_pinhole_and_opencv_distortion(tmp_path, model):
    root, *_ = make_dataset(tmp_path, SceneSpec(camera_model=model))
    cameras = parse(root).cameras
    p = CAMERA_PARAMS[model]
    expected = {
        "SIMPLE_PINHOLE": lambda: (p[0], p[0], p[1], p[2], [0, 0, 0, 0]),
        "PINHOLE": lambda: (p[0], p[1], p[2], p[3], [0, 0, 0, 0]),
        "SIMPLE_RADIAL": lambda: (p[0], p[0], p[1], p[2], [p[3], 0, 0, 0]),
        "RADIAL": lambda: (p[0], p[0], p[1], p[2], [p[3], p[4], 0, 0]),
        "OPENCV": lambda: (p[0], p[1], p[2], p[3], p[4:8]),
    }[model]()
    for value, name in zip(expected[:4], ("fx", "fy", "cx", "cy")):
        assert torch.allclose(getattr(cameras, name), torch.tensor(value, dtype=torch.float32))
    assert torch.allclose(cameras.distortion_params, torch.tensor(expected[4], dtype=torch.float32).expand(len(cameras), 4))
    assert cameras.width.tolist() == [WIDTH] * 6 and cameras.height.tolist() == [HEIGHT] * 6


def test_unsupported_camera_model(tmp_path):
    import pycolmap

    reconstruction, _, _ = build_reconstruction(SceneSpec())
    camera = pycolmap.Camera.create_from_model_name(1, "OPENCV_FISHEYE", 70.0, WIDTH, HEIGHT)
    reconstruction.cameras[1].model = camera.model
    reconstruction.cameras[1].params = camera.params
    write_model(reconstruction, tmp_path / "sparse" / "0")
    write_photos(reconstruction, tmp_path / "images")
    with pytest.raises(CpastUserError, match="OPENCV_FISHEYE.*not supported"):
        parse(tmp_path)


@pytest.mark.parametrize("model_dir", ["sparse/0", "sparse", "dense/sparse"])
def test_model_is_found_in_the_usual_places(tmp_path, model_dir):
    root, *_ = make_dataset(tmp_path, model_dir=model_dir)
    assert len(parse(root).image_filenames) == 6


def test_first_found_model_wins_and_colmap_path_overrides(tmp_path):
    root, *_ = make_dataset(tmp_path, SceneSpec(num_images=6), model_dir="sparse/0")
    reconstruction, _, _ = build_reconstruction(SceneSpec(num_images=4))
    write_model(reconstruction, root / "sparse")
    write_model(reconstruction, root / "elsewhere", binary=False)
    assert len(parse(root).image_filenames) == 6
    assert len(parse(root, colmap_path="elsewhere").image_filenames) == 4
    with pytest.raises(CpastUserError, match="nowhere"):
        parse(root, colmap_path="nowhere")


def test_images_are_ordered_by_image_id(tmp_path):
    spec = SceneSpec(num_images=4, image_ids=[7, 2, 9, 4], names=["d.png", "b.png", "a.png", "c.png"])
    root, _, _, poses = make_dataset(tmp_path, spec)
    outputs = parse(root, orient_up=False)
    assert [path.name for path in outputs.image_filenames] == ["b.png", "c.png", "d.png", "a.png"]
    world_rotation = torch.as_tensor(poses[2][:, :3].T, dtype=torch.float32)  # camera_to_world of image_id 2
    torch.testing.assert_close(outputs.cameras.camera_to_worlds[0, :, :3], world_rotation)


def test_missing_data_folder(tmp_path):
    with pytest.raises(CpastUserError, match="no_such_folder.*not found"):
        parse(tmp_path / "no_such_folder")


def test_no_model_says_where_it_looked_and_what_to_run(tmp_path):
    with pytest.raises(CpastUserError, match="sparse/0.*dense/sparse") as error:
        parse(tmp_path)
    assert "ns-process-data" not in str(error.value)
    (tmp_path / "images").mkdir()
    (tmp_path / "images" / "a.jpg").write_bytes(b"x")
    with pytest.raises(CpastUserError, match=f"ns-process-data images --data {tmp_path} --output-dir {tmp_path}"):
        parse(tmp_path)


def test_model_image_missing_from_images_folder(tmp_path):
    root, *_ = make_dataset(tmp_path)
    (root / "images" / "img_003.png").unlink()
    with pytest.raises(CpastUserError, match="img_003.png"):
        parse(root)


def test_photo_with_other_aspect_ratio_than_its_camera(tmp_path):
    from cpast_studio.data.image_io import write_image

    root, *_ = make_dataset(tmp_path)
    write_image(root / "images" / "img_002.png", np.zeros((WIDTH, HEIGHT, 3), np.uint8))  # rotated
    with pytest.raises(CpastUserError, match="img_002.png.*aspect"):
        parse(root)


def test_uniformly_downscaled_photos_are_accepted(tmp_path):
    from cpast_studio.data.image_io import write_image

    root, *_ = make_dataset(tmp_path)
    write_image(root / "images" / "img_002.png", np.zeros((HEIGHT // 2, WIDTH // 2, 3), np.uint8))
    assert parse(root).cameras.width[2] == WIDTH  # cameras keep the model's size


def test_fewer_than_two_registered_images(tmp_path):
    root, *_ = make_dataset(tmp_path, SceneSpec(num_images=1))
    with pytest.raises(CpastUserError, match="at least 2"):
        parse(root)


def test_no_sparse_points(tmp_path):
    reconstruction, _, _ = build_reconstruction(SceneSpec(points=np.zeros((0, 3))))
    write_model(reconstruction, tmp_path / "sparse" / "0")
    write_photos(reconstruction, tmp_path / "images")
    with pytest.raises(CpastUserError, match="no 3D points"):
        parse(tmp_path)


def test_corrupt_model_file(tmp_path):
    root, *_ = make_dataset(tmp_path, binary=False)
    (root / "sparse" / "0" / "cameras.txt").write_text("1 PINHOLE not_a_number\n")
    with pytest.raises(CpastUserError, match="could not read the COLMAP model"):
        parse(root)


def test_scene_is_read_once_for_all_splits(tmp_path):
    """Parsing twice from the same parser reuses the cached scene (train and val share it)."""
    root, *_ = make_dataset(tmp_path)
    parser = ColmapDataParserConfig(data=root, eval_every_n=3).setup()
    train = parser.get_dataparser_outputs("train")
    shutil.rmtree(root / "images")  # the second split must not read files again
    val = parser.get_dataparser_outputs("val")
    assert len(train.image_filenames) == 4 and len(val.image_filenames) == 2
