"""Track completion on real rendered photos: a textured facade rendered exactly into three photos
(a homography per photo), its points observed in two of them, the third observing only its right
edge. The third photo's other points are found at their true projections; nothing is found in a
photo of another wall, under a mask, nor in a photo that sees the facade from too far round; the
mapping step runs the rounds and keeps the model's reprojection error."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from cpast_dataparser.process_data import track_completion
from cpast_dataparser.process_data.mapping import complete_tracks
from cpast_dataparser.process_data.photos import Photo
from cpast_studio.data.image_io import write_image
from cpast_studio.utils.pycolmap_import import pycolmap
from test_process_data_mapping import look_at

WIDTH, HEIGHT, FOCAL = 480, 360, 500.0
TEXTURE_PX_PER_UNIT = 200.0  # the facade y = 0, x in [-3, 3], z in [0, 4]
NUM_RIGHT_EDGE = 7  # points on the facade's right edge: the third photo's own observations


def facade_texture(seed: int) -> np.ndarray:
    """uint8 [800, 1200]: smoothed noise, like weathered stone."""
    noise = np.random.default_rng(seed).normal(size=(800, 1200)).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 2.0)
    return np.clip(128 + 60 * smooth / smooth.std(), 0, 255).astype(np.uint8)


def render(texture: np.ndarray, pose: pycolmap.Rigid3d) -> np.ndarray:
    """The facade as the photo at `pose` sees it (PINHOLE, COLMAP's pixel centres at +0.5)."""
    rotation, translation = pose.rotation.matrix(), pose.translation
    intrinsics = np.array([[FOCAL, 0, WIDTH / 2], [0, FOCAL, HEIGHT / 2], [0, 0, 1]])
    facade_from_texture = np.array([[1 / TEXTURE_PX_PER_UNIT, 0, -3], [0, -1 / TEXTURE_PX_PER_UNIT, 4], [0, 0, 1]])
    opencv_from_colmap = np.array([[1, 0, -0.5], [0, 1, -0.5], [0, 0, 1]])
    homography = opencv_from_colmap @ intrinsics @ np.c_[rotation[:, 0], rotation[:, 2], translation] @ facade_from_texture
    return cv2.warpPerspective(texture, homography, (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR)


def project(pose: pycolmap.Rigid3d, points: np.ndarray) -> np.ndarray:
    in_camera = points @ pose.rotation.matrix().T + pose.translation
    return FOCAL * in_camera[:, :2] / in_camera[:, 2:] + np.array([WIDTH / 2, HEIGHT / 2])


def facade_model(tmp_path: Path, azimuths=(-12.0, 0.0, 12.0), third_texture_seed: int = 0, third_mask=None):
    """(model, photos by name, points [n, 3]): photos at `azimuths` (degrees) 8 units from the
    facade; the points observed, at their exact projections, by the first two photos, the third
    observing those of the right edge (x = 1.2) only."""
    points = np.stack(np.meshgrid(np.linspace(-1.2, 1.2, 9), [0.0], np.linspace(1.0, 3.0, 7)), -1).reshape(-1, 3)
    right_edge = np.flatnonzero(points[:, 0] == points[:, 0].max())
    model, photos = pycolmap.Reconstruction(), {}
    for index, azimuth in enumerate(np.deg2rad(azimuths)):
        pose = look_at(np.array([8 * np.sin(azimuth), -8 * np.cos(azimuth), 2.0]), np.array([0.0, 0.0, 2.0]))
        camera = pycolmap.Camera.create_from_model_name(index + 1, "PINHOLE", FOCAL, WIDTH, HEIGHT)
        model.add_camera_with_trivial_rig(camera)
        observations = project(pose, points if index < 2 else points[right_edge])
        name = f"img_{index}.png"
        model.add_image_with_trivial_frame(pycolmap.Image(name=name, keypoints=observations, camera_id=index + 1, image_id=index + 1), pose)
        write_image(tmp_path / name, render(facade_texture(third_texture_seed if index == 2 else 0), pose))
        mask = None
        if index == 2 and third_mask is not None:
            mask = tmp_path / f"{name}.mask.png"
            write_image(mask, third_mask)
        photos[name] = Photo(name, tmp_path / name, (WIDTH, HEIGHT), mask)
    for point_index, xyz in enumerate(points):
        elements = [pycolmap.TrackElement(1, point_index), pycolmap.TrackElement(2, point_index)]
        if point_index in right_edge:
            elements.append(pycolmap.TrackElement(3, int(np.flatnonzero(right_edge == point_index)[0])))
        model.add_point3D(xyz, pycolmap.Track(elements))
    return model, photos, points


def found_in_third(model) -> dict:
    """{point3D_id: observed pixel} of the third photo's observations added after its own."""
    image = model.images[3]
    return {point.point3D_id: point.xy for point in list(image.points2D)[NUM_RIGHT_EDGE:] if point.has_point3D()}


def test_the_points_are_found_in_the_photo_that_misses_them_at_their_true_projections(tmp_path):
    model, photos, points = facade_model(tmp_path)
    added = track_completion.add_observations(model, photos)
    found = found_in_third(model)
    assert added == len(found) >= 0.9 * (len(points) - NUM_RIGHT_EDGE)
    truth = project(model.images[3].cam_from_world(), np.array([model.points3D[i].xyz for i in found]))
    errors = np.linalg.norm(np.array(list(found.values())) - truth, axis=1)
    assert errors.max() < 0.3  # px; the rendering is exact, the NCC peak sub-pixel
    assert all(point.track.length() == 3 for point in model.points3D.values())
    assert track_completion.add_observations(model, photos) == 0  # nothing is added twice


def test_a_photo_of_another_wall_gets_no_observations(tmp_path):
    model, photos, _ = facade_model(tmp_path, third_texture_seed=1)
    assert track_completion.add_observations(model, photos) == 0


def test_nothing_is_found_under_a_mask(tmp_path):
    keep = np.ones((HEIGHT, WIDTH), bool)
    keep[:, :WIDTH // 2 + 10] = False  # a person over the left half and the middle column of points
    model, photos, points = facade_model(tmp_path, third_mask=keep)
    track_completion.add_observations(model, photos)
    found = np.array(list(found_in_third(model).values()))
    assert len(found) >= 0.3 * (len(points) - NUM_RIGHT_EDGE)  # three columns of seven left to find
    assert np.all(found[:, 0] >= WIDTH // 2 + 10)


def test_a_photo_from_too_far_round_is_not_searched(tmp_path):
    angle = track_completion.MAX_VIEW_ANGLE_DEG + 5
    model, photos, _ = facade_model(tmp_path, azimuths=(-6.0, 0.0, angle))
    assert track_completion.add_observations(model, photos) == 0


def test_the_mapping_step_completes_tracks_and_keeps_the_reprojection_error(tmp_path, capsys):
    model, photos, points = facade_model(tmp_path)
    complete_tracks(model, list(photos.values()))
    assert model.compute_mean_track_length() == pytest.approx(3.0, abs=0.1)
    assert model.compute_mean_reprojection_error() < 0.3
    assert "tracks completed:" in capsys.readouterr().out
