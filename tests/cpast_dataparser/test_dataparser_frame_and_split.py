"""Normalized frame (robust, invertible, upright), rays vs. COLMAP projection, resizing,
overrides, the train/eval split and the gray flags."""

import cv2
import numpy as np
import pytest
import torch

import synthetic_photos as photos
from colmap_scene import CENTER, HEIGHT, WIDTH, SceneSpec, make_dataset
from cpast_dataparser.colmap_dataparser_config import ColmapDataParserConfig
from cpast_dataparser.normalization import rotation_between
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.data.image_io import write_image
from cpast_studio.utils.errors import CpastUserError


def parse(root, split="train", **options):
    return ColmapDataParserConfig(data=root, **options).setup().get_dataparser_outputs(split)


def random_rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def camera_centers(poses):  # {image_id: [3, 4]} -> [n, 3] in image_id order
    return np.array([-poses[i][:, :3].T @ poses[i][:, 3] for i in sorted(poses)])


def test_normalization_ignores_two_percent_far_outliers(tmp_path):
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(1000, 3))
    inliers = CENTER + directions[:980] / np.linalg.norm(directions[:980], axis=1, keepdims=True) * rng.uniform(0, 1, (980, 1)) ** (1 / 3)
    outliers = CENTER + directions[980:] / np.linalg.norm(directions[980:], axis=1, keepdims=True) * 200.0
    root, *_ = make_dataset(tmp_path, SceneSpec(points=np.concatenate([inliers, outliers])))
    outputs = parse(root, orient_up=False)
    center = outputs.normalized_to_world(np.zeros((1, 3)))[0]
    radius = 1.0 / outputs.dataparser_scale
    assert np.linalg.norm(center - CENTER) < 0.1
    assert 1.0 <= radius <= 1.25  # the unit ball of inliers, plus the margin; not 200
    inside = np.linalg.norm(outputs.world_to_normalized(inliers), axis=1) < 1.0
    assert inside.mean() > 0.99


def test_the_sphere_holds_a_tower_of_few_points_but_not_far_outliers(tmp_path):
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(940, 3))
    body = CENTER + directions / np.linalg.norm(directions, axis=1, keepdims=True) * rng.uniform(0, 1, (940, 1)) ** (1 / 3)
    tower = CENTER + np.stack([np.zeros(40), np.zeros(40), np.linspace(1.0, 1.5, 40)], axis=1)  # 4% of the points
    outliers = CENTER + rng.normal(size=(20, 3)) * 200.0  # 2%
    root, *_ = make_dataset(tmp_path, SceneSpec(points=np.concatenate([body, tower, outliers])))
    outputs = parse(root, orient_up=False)
    assert np.linalg.norm(outputs.world_to_normalized(tower), axis=1).max() <= 1.0  # the tower's top is inside
    assert 1.0 / outputs.dataparser_scale < 2.0  # the outliers are not


@pytest.mark.parametrize("offset", [0.0, 3e6], ids=["local", "georeferenced"])
def test_world_normalized_round_trip_and_camera_poses(tmp_path, offset):
    spec = SceneSpec(world_rotation=random_rotation(1), world_offset=np.array([offset, -offset, 0.5 * offset]))
    root, _, points, poses = make_dataset(tmp_path, spec)
    outputs = parse(root)
    np.testing.assert_allclose(outputs.normalized_to_world(outputs.world_to_normalized(points)), points, atol=1e-6)
    origins = outputs.cameras.camera_to_worlds[:, :, 3].double().numpy()
    np.testing.assert_allclose(origins, outputs.world_to_normalized(camera_centers(poses)), atol=1e-5)
    frame_rotation = outputs.dataparser_transform[:, :3].double().numpy()
    for k, image_id in enumerate(sorted(poses)):
        expected = frame_rotation @ poses[image_id][:, :3].T
        np.testing.assert_allclose(outputs.cameras.camera_to_worlds[k, :, :3].double().numpy(), expected, atol=1e-5)
    # normalized = scale * (transform @ [world; 1])
    transform = outputs.dataparser_transform.double().numpy()
    homogeneous = np.concatenate([points, np.ones((len(points), 1))], axis=1)
    np.testing.assert_allclose(outputs.dataparser_scale * homogeneous @ transform.T, outputs.world_to_normalized(points), atol=1e-6)


def test_scene_is_turned_upright(tmp_path):
    root, *_ = make_dataset(tmp_path, SceneSpec(world_rotation=random_rotation(2)))
    up = -parse(root).cameras.camera_to_worlds[:, :, 1].mean(0)
    assert torch.allclose(up / up.norm(), torch.tensor([0.0, 0.0, 1.0]), atol=1e-5)
    assert torch.allclose(parse(root, orient_up=False).dataparser_transform[:, :3], torch.eye(3, dtype=torch.float64))


def test_rotation_between_handles_opposite_vectors():
    for source in (np.array([0, 0, -1.0]), np.array([0.6, 0.0, -0.8]), np.array([1.0, 0, 0])):
        for target in (np.array([0, 0, 1.0]), -source):
            rotation = rotation_between(source, target)
            np.testing.assert_allclose(rotation @ source, target, atol=1e-12)
            np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
            assert np.linalg.det(rotation) == pytest.approx(1.0)


def test_center_and_radius_overrides(tmp_path):
    root, *_ = make_dataset(tmp_path)
    outputs = parse(root, orient_up=False, scene_center=(1.0, 2.0, 3.0), scene_radius=5.0)
    assert outputs.dataparser_scale == pytest.approx(0.2)
    torch.testing.assert_close(outputs.dataparser_transform, torch.tensor([[1.0, 0, 0, -1], [0, 1, 0, -2], [0, 0, 1, -3]], dtype=torch.float64))
    with pytest.raises(CpastUserError, match="scene_radius"):
        parse(root, scene_radius=-1.0)
    with pytest.raises(CpastUserError, match="scene_radius_percentile"):
        parse(root, scene_radius_percentile=1.5)


@pytest.mark.parametrize("max_image_size, size", [(40, (40, 30)), (50, (50, 38)), (1000, (80, 60)), (0, (80, 60))])
def test_resizing_scales_intrinsics_and_never_upscales(tmp_path, max_image_size, size):
    root, *_ = make_dataset(tmp_path)
    full = parse(root, max_image_size=0).cameras
    cameras = parse(root, max_image_size=max_image_size).cameras
    assert (int(cameras.width[0]), int(cameras.height[0])) == size
    scale_x, scale_y = size[0] / WIDTH, size[1] / HEIGHT
    torch.testing.assert_close(cameras.fx, full.fx * scale_x)
    torch.testing.assert_close(cameras.cx, full.cx * scale_x)
    torch.testing.assert_close(cameras.fy, full.fy * scale_y)
    torch.testing.assert_close(cameras.cy, full.cy * scale_y)
    torch.testing.assert_close(cameras.distortion_params, full.distortion_params)


def opencv_undistort(pixels: np.ndarray, matrix: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """[n, 2] pixels undistorted by OpenCV to 1e-12 (undistortPointsIter in OpenCV 4, whose
    undistortPoints takes no criteria; OpenCV 5 has only undistortPoints, with criteria)."""
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    points = pixels.reshape(-1, 1, 2)
    if hasattr(cv2, "undistortPointsIter"):
        return cv2.undistortPointsIter(points, matrix, distortion, None, matrix, criteria).reshape(-1, 2)
    return cv2.undistortPoints(points, matrix, distortion, R=None, P=matrix, criteria=criteria).reshape(-1, 2)


@pytest.mark.parametrize("max_image_size", [0, 40])
def test_rays_match_colmap_projection_of_a_distorted_camera(tmp_path, max_image_size):
    """Project points with pycolmap (OPENCV distortion), undistort the pixels with OpenCV, and
    the normalized points must lie on the rays of the normalized pinhole cameras."""
    root, reconstruction, *_ = make_dataset(tmp_path, SceneSpec(camera_model="OPENCV", world_rotation=random_rotation(3)))
    outputs = parse(root, max_image_size=max_image_size)
    rng = np.random.default_rng(5)
    world_points = CENTER @ random_rotation(3).T + rng.normal(0, 0.7, (200, 3))
    normalized_points = torch.as_tensor(outputs.world_to_normalized(world_points), dtype=torch.float32)
    for k, image_id in enumerate(sorted(reconstruction.images)):
        image, camera = reconstruction.images[image_id], reconstruction.cameras[reconstruction.images[image_id].camera_id]
        distorted = np.array([image.project_point(p) for p in world_points])  # [n, 2], COLMAP pixels
        inside = np.all((distorted > 0) & (distorted < [camera.width, camera.height]), axis=1)
        assert inside.sum() > 50
        fx, fy, cx, cy, *distortion = camera.params
        opencv_matrix = np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1]])  # OpenCV: centers at 0
        undistorted = opencv_undistort(distorted[inside] - 0.5, opencv_matrix, np.array(distortion)) + 0.5
        scale = float(outputs.cameras.width[k]) / camera.width
        pixels = torch.as_tensor(undistorted * scale, dtype=torch.float32)
        rays = outputs.cameras.rays_for_pixels(torch.full((len(pixels),), k), pixels)
        offsets = normalized_points[torch.as_tensor(inside)] - rays.origins
        along = (offsets * rays.directions).sum(-1, keepdim=True)
        distances = (offsets - along * rays.directions).norm(dim=-1)
        assert float(distances.max()) < 1e-3  # the scene radius is 1
        assert float(along.min()) > 0  # in front of the camera


def test_eval_every_n_and_named_eval_images(tmp_path):
    root, *_ = make_dataset(tmp_path)
    names = lambda outputs: [p.name for p in outputs.image_filenames]  # noqa: E731
    assert names(parse(root, "train", eval_every_n=3)) == ["img_001.png", "img_002.png", "img_004.png", "img_005.png"]
    assert names(parse(root, "val", eval_every_n=3)) == ["img_000.png", "img_003.png"]
    assert names(parse(root, "test", eval_image_names=["img_004.png", "img_002.png"])) == ["img_002.png", "img_004.png"]
    assert len(parse(root, "train").image_filenames) == 6
    assert names(parse(root, "val")) == ["img_000.png"]  # no eval images: the first training image


def test_split_errors(tmp_path):
    root, *_ = make_dataset(tmp_path)
    with pytest.raises(CpastUserError, match="eval_every_n"):
        parse(root, eval_every_n=1)
    with pytest.raises(CpastUserError, match="eval_image_names.*typo.png"):
        parse(root, eval_image_names=["typo.png"])
    with pytest.raises(CpastUserError, match="leave some for training"):
        parse(root, eval_image_names=[f"img_{i:03d}.png" for i in range(6)])


def test_train_and_eval_share_one_frame(tmp_path):
    root, *_ = make_dataset(tmp_path)
    train, val = parse(root, "train", eval_every_n=2), parse(root, "val", eval_every_n=2)
    torch.testing.assert_close(train.dataparser_transform, val.dataparser_transform)
    assert train.dataparser_scale == val.dataparser_scale
    everything = parse(root, "train")
    assert everything.dataparser_scale == train.dataparser_scale


def write_photo(root, name, image):
    write_image(root / "images" / name, cv2.resize(image, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA))


def test_gray_flags_detected_from_files_with_overrides(tmp_path):
    names = ["gray.png", "sepia.jpg", "dome.jpg", "cyan.png", "grayrgb.jpg", "sky.jpg"]
    root, *_ = make_dataset(tmp_path, SceneSpec(names=names))
    write_photo(root, "gray.png", photos.gray_photo())
    write_photo(root, "sepia.jpg", photos.sepia_print())
    write_photo(root, "dome.jpg", photos.gray_building_red_dome())
    write_photo(root, "cyan.png", photos.cyanotype())
    write_photo(root, "grayrgb.jpg", photos.noisy_gray_jpeg())
    write_photo(root, "sky.jpg", photos.stone_under_blue_sky())
    flags = parse(root).metadata[MetadataKey.IS_GRAY]
    assert flags.dtype == torch.bool and flags.tolist() == [True, True, False, True, True, False]
    forced = parse(root, gray_image_names=["dome.jpg"], color_image_names=["sepia.jpg"]).metadata[MetadataKey.IS_GRAY]
    assert forced.tolist() == [True, False, True, True, True, False]
    val = parse(root, "val", eval_image_names=["dome.jpg", "cyan.png"]).metadata[MetadataKey.IS_GRAY]
    assert val.tolist() == [False, True]
    with pytest.raises(CpastUserError, match="both"):
        parse(root, gray_image_names=["dome.jpg"], color_image_names=["dome.jpg"])
    with pytest.raises(CpastUserError, match="gray_image_names.*nope.jpg"):
        parse(root, gray_image_names=["nope.jpg"])


def test_gray_detection_ignores_masked_out_pixels(tmp_path):
    from test_dataparser_gray_detection import color_chart_on_gray_print

    root, *_ = make_dataset(tmp_path, SceneSpec(num_images=2, names=["chart.png", "plain.png"]))
    image, keep = color_chart_on_gray_print()
    write_photo(root, "chart.png", image)
    write_photo(root, "plain.png", image)
    mask = cv2.resize(keep.astype(np.uint8) * 255, (WIDTH, HEIGHT), interpolation=cv2.INTER_NEAREST)
    write_image(root / "masks" / "chart.png.png", mask)
    assert parse(root).metadata[MetadataKey.IS_GRAY].tolist() == [True, False]


def test_undistorted_image_puts_colmap_projections_at_pinhole_pixels():
    """A blob drawn where pycolmap projects a point (OPENCV distortion) lands, after
    `undistort_image` (what the datamanager does), where the pinhole model projects it."""
    import pycolmap

    from cpast_studio.cameras.cameras import undistort_image

    params = [300.0, 310.0, 160.0, 120.5, -0.12, 0.03, 0.002, -0.0015]
    camera = pycolmap.Camera.create_from_model_name(1, "OPENCV", 300.0, 320, 240)
    camera.params = params
    intrinsics = np.array([[params[0], 0, params[2]], [0, params[1], params[3]], [0, 0, 1.0]])
    ys, xs = np.mgrid[0:240, 0:320] + 0.5  # COLMAP pixel centers
    for point in ([0.3, 0.25, 1.0], [-0.4, -0.3, 1.0], [0.0, 0.0, 1.0]):
        distorted = camera.img_from_cam(np.array(point))
        blob = np.exp(-((xs - distorted[0]) ** 2 + (ys - distorted[1]) ** 2) / (2 * 2.0**2)).astype(np.float32)
        undistorted = undistort_image(blob, intrinsics, np.array(params[4:]))
        weights = np.where(undistorted > 0.05, undistorted, 0)
        centroid = np.array([(weights * xs).sum(), (weights * ys).sum()]) / weights.sum()
        pinhole = intrinsics[:2, :2] @ np.array(point[:2]) + intrinsics[:2, 2]
        assert np.linalg.norm(centroid - pinhole) < 0.05
