"""The checks of ns-process-data's mapping on a small exact model (8 or 12 cameras around a box
of points, the verified matches their exact projections): a photo posed at the wrong place is
dropped by the agreement of its strong verified pairs, a group posed wrong as a block by the
links between groups, a block hanging on one photo by the overlap its matches do not confirm
(and kept where they do), weak wrong pairs drop nothing, the points are filtered after a drop,
a shared camera's principal point is refined and a photo's own is not, photos posed at another
scale than most are dropped; and the pose errors of
the benchmark survive the model's own similarity frame and single wrong poses."""

import sys
from pathlib import Path

import numpy as np
import pytest

from cpast_dataparser.process_data.covisibility import observed_points, posed_onto_others, seen_share
from cpast_dataparser.process_data.mapping import (MIN_PHOTOS_PER_PRINCIPAL_POINT, drop_disagreeing_photos, drop_photos_at_another_scale,
                                                   refine_shared_principal_points)
from cpast_dataparser.process_data.pair_agreement import MIN_PAIR_INLIERS, image_agreement, pair_agreement, shares_by_image
from cpast_studio.utils.pycolmap_import import pycolmap

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples"))
from synthetic.pose_errors import pose_errors  # noqa: E402

NUM_VIEWS = 8
WIDTH, HEIGHT, FOCAL = 640, 480, 600.0


def look_at(center: np.ndarray, target: np.ndarray) -> pycolmap.Rigid3d:
    forward = (target - center) / np.linalg.norm(target - center)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    rotation = np.stack([right, np.cross(forward, right), forward])  # rows: camera x (right), y (down), z
    return pycolmap.Rigid3d(pycolmap.Rotation3d(rotation), -rotation @ center)


def exact_model(rng, num_views=NUM_VIEWS, one_camera=False, principal_point=(WIDTH / 2, HEIGHT / 2)):
    """(reconstruction, points [n, 3]): num_views cameras on an arc of 120 degrees at 10 units,
    looking at points in a 4-unit box at the origin; each photo its own camera, or one_camera."""
    model = pycolmap.Reconstruction()
    for index, azimuth in enumerate(np.deg2rad(np.linspace(-60, 60, num_views))):
        camera_id = 1 if one_camera else index + 1
        if camera_id not in model.cameras:
            camera = pycolmap.Camera.create_from_model_name(camera_id, "PINHOLE", FOCAL, WIDTH, HEIGHT)
            camera.params = np.array([FOCAL, FOCAL, *principal_point])
            model.add_camera_with_trivial_rig(camera)
        center = np.array([10 * np.sin(azimuth), -10 * np.cos(azimuth), rng.uniform(1, 3)])
        image = pycolmap.Image(name=f"img_{index}.png", keypoints=np.zeros((0, 2)), camera_id=camera_id, image_id=index + 1)
        model.add_image_with_trivial_frame(image, look_at(center, rng.normal(0, 0.3, 3)))
    return model, rng.uniform(-2, 2, (400, 3))


def project(model, name: str, points: np.ndarray) -> np.ndarray:
    image = model.find_image_with_name(name)
    cam_points = points @ image.cam_from_world().rotation.matrix().T + image.cam_from_world().translation
    return model.cameras[image.camera_id].img_from_cam(cam_points)  # [n, 2]


def verified_pairs(model, points, rng):
    """Every pair's matches: 200 shared points, projected with 0.3 px of noise."""
    names = sorted(model.images[i].name for i in model.reg_image_ids())
    pairs = []
    for a, first in enumerate(names):
        for second in names[a + 1:]:
            shared = points[rng.choice(len(points), 200, replace=False)]
            pairs.append((first, second, project(model, first, shared) + rng.normal(0, 0.3, (200, 2)),
                          project(model, second, shared) + rng.normal(0, 0.3, (200, 2))))
    return pairs


def rotate_pose(model, name: str, degrees: float) -> None:
    """The photo's pose in `model` tilted about its horizontal axis (a wrong registration)."""
    image = model.find_image_with_name(name)
    turn = pycolmap.Rotation3d(np.array([np.sin(np.deg2rad(degrees) / 2), 0.0, 0.0, np.cos(np.deg2rad(degrees) / 2)]))
    model.frames[image.frame_id].rig_from_world = pycolmap.Rigid3d(turn, np.zeros(3)) * image.cam_from_world()


def turn_as_a_block(model, names, degrees: float = 90.0) -> None:
    """The world turned about the vertical for these cameras only, which moves them round the
    building by -degrees (a wing posed onto another)."""
    half = np.deg2rad(degrees) / 2
    turn = pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([0.0, 0.0, np.sin(half), np.cos(half)])), np.zeros(3))
    for name in names:
        image = model.find_image_with_name(name)
        model.frames[image.frame_id].rig_from_world = image.cam_from_world() * turn


def test_a_photo_posed_at_the_wrong_place_is_dropped(capsys):
    rng = np.random.default_rng(0)
    model, points = exact_model(rng)
    pairs = verified_pairs(model, points, rng)
    assert min(image_agreement(model, pairs).values()) > 0.99  # the true poses explain their matches
    drop_disagreeing_photos(model, pairs)
    assert model.num_reg_images() == NUM_VIEWS
    rotate_pose(model, "img_3.png", 5.0)
    agreement = image_agreement(model, pairs)
    assert agreement["img_3.png"] < 0.3 and all(share > 0.75 for name, share in agreement.items() if name != "img_3.png")
    drop_disagreeing_photos(model, pairs)
    assert sorted(model.images[i].name for i in model.reg_image_ids()) == [f"img_{i}.png" for i in range(NUM_VIEWS) if i != 3]
    assert "img_3.png" in capsys.readouterr().err


def test_a_group_joined_on_weak_pairs_and_posed_wrong_is_dropped(capsys):
    """Photos 5-7 match each other strongly but the rest only weakly (below MIN_PAIR_INLIERS), and
    the model has them turned as a block (a wing posed mirrored): each agrees with its own strong
    pairs, so only the group check can see it."""
    rng = np.random.default_rng(4)
    model, points = exact_model(rng)
    wing = {"img_5.png", "img_6.png", "img_7.png"}
    pairs = []
    for first, second, points_first, points_second in verified_pairs(model, points, rng):
        keep = MIN_PAIR_INLIERS - 1 if len({first, second} & wing) == 1 else len(points_first)  # weak across the join
        pairs.append((first, second, points_first[:keep], points_second[:keep]))
    turn_as_a_block(model, wing)
    assert all(share > 0.99 for share in image_agreement(model, pairs).values())
    drop_disagreeing_photos(model, pairs)
    assert sorted(model.images[i].name for i in model.reg_image_ids()) == [f"img_{i}.png" for i in range(5)]
    assert "3 photo(s) not linked" in capsys.readouterr().err


def tied_by(model, true_pairs, block: set, ties: list, rng) -> list:
    """verified_pairs of the true model (`true_pairs`) where the pairs across `block`'s border
    keep MIN_PAIR_INLIERS - 1 matches except the `ties` (pairs of names), whose 200 matches are
    `model`'s own projections (bundle adjustment fitted the model to them, right or wrong)."""
    pairs = []
    for first, second, points_first, points_second in true_pairs:
        if len({first, second} & block) != 1:
            pairs.append((first, second, points_first, points_second))
        elif {first, second} in [set(tie) for tie in ties]:
            shared = rng.uniform(-2, 2, (200, 3))
            pairs.append((first, second, project(model, first, shared), project(model, second, shared)))
        else:
            pairs.append((first, second, points_first[:MIN_PAIR_INLIERS - 1], points_second[:MIN_PAIR_INLIERS - 1]))
    return pairs


BLOCK = {"img_9.png", "img_10.png", "img_11.png"}  # of 12 photos at azimuths -60 to 60 degrees: the last three


def block_model(turn_degrees: float, rng, ties=(("img_8.png", "img_9.png"),)):
    """(12-photo exact model with BLOCK turned by turn_degrees as a block and sparse points seen by
    all, its verified pairs): BLOCK tied to the rest by the strong pairs `ties` and weak true ones."""
    model, points = exact_model(rng, 12)
    true_pairs = verified_pairs(model, points, rng)
    turn_as_a_block(model, BLOCK, turn_degrees)
    add_points(model, points, [{model.images[i].name: 0.0 for i in model.reg_image_ids()}] * len(points))
    return model, tied_by(model, true_pairs, BLOCK, list(ties), rng)


ONE_PAIR = (("img_8.png", "img_9.png"),)
TWO_PAIRS_TO_ONE_PHOTO = (("img_8.png", "img_9.png"), ("img_8.png", "img_10.png"))


@pytest.mark.parametrize("turn_degrees, ties, dropped", [(98.2, ONE_PAIR, True), (98.2, TWO_PAIRS_TO_ONE_PHOTO, True),
                                                         (0.0, ONE_PAIR, False)])
def test_a_block_hanging_on_one_photo_goes_where_the_model_poses_it_onto_photos_that_contradict_it(capsys, turn_degrees, ties, dropped):
    """Photos 9-11 (azimuths 38-60 degrees) tied to the rest by strong pairs to photo 8 that the
    model agrees with (the group check links them) and weak ones. Turned onto photos 0-2 (a side of
    a symmetric building posed onto another) they overlap them there, and their weak true matches
    disagree: they go. Where they belong, the weak matches of the photos they overlap agree: they stay."""
    model, pairs = block_model(turn_degrees, np.random.default_rng(6), ties)
    assert all(share > 0.99 for share in image_agreement(model, pairs).values())  # the strong pairs agree
    drop_disagreeing_photos(model, pairs)
    kept = sorted(model.images[i].name for i in model.reg_image_ids())
    assert kept == sorted(f"img_{i}.png" for i in range(9 if dropped else 12))
    assert ("3 photo(s) posed as a block onto other photos their matches do not confirm" in capsys.readouterr().err) == dropped


def test_a_block_overlapping_the_others_with_confirming_matches_is_not_posed_onto_them():
    model, _ = block_model(98.2, np.random.default_rng(6))
    others = {model.images[i].name for i in model.reg_image_ids()} - BLOCK
    seen = observed_points(model)
    assert seen_share(model, seen["img_9.png"], "img_9.png", "img_0.png") > 0.9  # turned onto photo 0
    assert seen_share(model, seen["img_9.png"], "img_9.png", "img_8.png") < 0.1  # 109 degrees apart now
    assert posed_onto_others(model, BLOCK, others, set(), seen)
    every_pair = {frozenset((first, second)) for first in BLOCK for second in others}
    assert not posed_onto_others(model, BLOCK, others, every_pair, seen)


def test_one_photo_on_one_strong_pair_stays(capsys):
    rng = np.random.default_rng(7)
    model, points = exact_model(rng)
    pairs = tied_by(model, verified_pairs(model, points, rng), {"img_7.png"}, [("img_6.png", "img_7.png")], rng)
    drop_disagreeing_photos(model, pairs)
    assert model.num_reg_images() == NUM_VIEWS and "left out" not in capsys.readouterr().err


def add_points(model, points: np.ndarray, seen_by: list) -> list:
    """Ids of points [n, 3] added to `model`: point i observed by the images seen_by[i] ({name:
    pixel offset}) at its projection plus that offset. An image's observations are set once."""
    observations = {}  # name: [(point index, pixel [2])]
    for index, offsets in enumerate(seen_by):
        for name, offset in offsets.items():
            observations.setdefault(name, []).append((index, project(model, name, points[index:index + 1])[0] + offset))
    tracks = [pycolmap.Track() for _ in points]
    for name, seen in observations.items():
        image = model.find_image_with_name(name)
        image.points2D = pycolmap.Point2DList([pycolmap.Point2D(pixel) for _, pixel in seen])
        for point2D_index, (index, _) in enumerate(seen):
            tracks[index].add_element(image.image_id, point2D_index)
    return [model.add_point3D(xyz, track) for xyz, track in zip(points, tracks)]


def test_after_a_drop_the_observations_the_model_no_longer_explains_are_deleted():
    rng = np.random.default_rng(3)
    model, points = exact_model(rng)
    everyone = {f"img_{i}.png": 0.0 for i in range(NUM_VIEWS)}
    one_off = {"img_0.png": 60.0, "img_1.png": 0.0, "img_2.png": 0.0}  # one observation 60 px off
    ids = add_points(model, points[:51], [everyone] * 50 + [one_off])
    pairs = verified_pairs(model, points, rng)
    rotate_pose(model, "img_3.png", 5.0)
    drop_disagreeing_photos(model, pairs)
    assert model.find_image_with_name("img_3.png").frame_id not in model.reg_frame_ids()
    assert model.points3D[ids[-1]].track.length() == 2  # the observation 60 px off is deleted, as COLMAP's mapper does
    assert all(model.points3D[i].track.length() == NUM_VIEWS - 1 for i in ids[:-1])
    assert model.compute_mean_reprojection_error() < 1.0


def test_weak_wrong_pairs_do_not_drop_a_right_photo(capsys):
    """SIFT's loose ratio test verifies many weak wrong pairs (one window over): here img_3 has
    right pairs of 60 matches with its neighbours and wrong ones just under MIN_PAIR_INLIERS with
    the far photos. The check judges by the strong pairs, so the right pose stays."""
    rng = np.random.default_rng(2)
    model, points = exact_model(rng)
    pairs = []
    for first, second, points_first, points_second in verified_pairs(model, points, rng):
        if "img_3.png" not in (first, second):
            pairs.append((first, second, points_first, points_second))
        elif {first, second} & {"img_2.png", "img_4.png"}:
            pairs.append((first, second, points_first[:60], points_second[:60]))
        else:  # matches to points one "course" (0.7 units) higher
            other = second if first == "img_3.png" else first
            shown = points[rng.choice(len(points), MIN_PAIR_INLIERS - 1, replace=False)]
            pairs.append(("img_3.png", other, project(model, "img_3.png", shown),
                          project(model, other, shown + np.array([0.0, 0.0, 0.7]))))
    assert image_agreement(model, pairs)["img_3.png"] > 0.99
    drop_disagreeing_photos(model, pairs)
    assert model.num_reg_images() == NUM_VIEWS and "disagree" not in capsys.readouterr().err
    counted = shares_by_image(pair_agreement(model, pairs, min_inliers=1))
    assert counted["img_3.png"] < 0.5  # the weak pairs are wrong: counted, they would drop it


def test_pose_errors_after_a_similarity_and_with_a_wrong_pose():
    rng = np.random.default_rng(1)
    truth, _ = exact_model(rng)
    estimate = pycolmap.Reconstruction(truth)
    moved = pycolmap.Sim3d(0.37, pycolmap.Rotation3d(np.array([0.3, -0.2, 0.5, 0.78]) / np.linalg.norm([0.3, -0.2, 0.5, 0.78])),
                           np.array([5.0, -2.0, 11.0]))
    estimate.transform(moved)
    errors = pose_errors(estimate, truth, width=4.0)
    assert errors.accurate().all() and np.nanmax(errors.rotation_deg) < 1e-4 and np.nanmax(errors.center) < 1e-6
    true_points = rng.normal(0, 3, (5, 3))  # a mesh's vertices in the true frame, moved with the model and back
    in_estimate = moved.scale * true_points @ moved.rotation.matrix().T + moved.translation
    assert np.abs(errors.to_true_frame(in_estimate) - true_points).max() < 1e-6
    rotate_pose(estimate, "img_5.png", 10.0)
    estimate.deregister_frame(estimate.find_image_with_name("img_1.png").frame_id)
    errors = pose_errors(estimate, truth, width=4.0)
    by_name = dict(zip(errors.names, errors.rotation_deg))
    assert by_name["img_5.png"] == pytest.approx(10.0, abs=1e-3) and np.isnan(by_name["img_1.png"])
    summary = errors.summary()
    assert (summary["photos"], summary["posed"], summary["accurate"]) == (NUM_VIEWS, NUM_VIEWS - 1, NUM_VIEWS - 2)


@pytest.mark.parametrize("one_camera", [True, False])
def test_the_principal_point_is_refined_only_where_many_photos_share_the_camera(one_camera):
    rng = np.random.default_rng(5)
    true_principal_point = (WIDTH / 2 + 24.0, HEIGHT / 2 - 16.0)  # a cropped scan's, as the generator's
    model, points = exact_model(rng, MIN_PHOTOS_PER_PRINCIPAL_POINT + 2, one_camera, true_principal_point)
    add_points(model, points, [{model.images[i].name: 0.0 for i in model.reg_image_ids()}] * len(points))
    for camera in model.cameras.values():  # where COLMAP's mapper leaves it: the image centre
        camera.params = np.array([FOCAL, FOCAL, WIDTH / 2, HEIGHT / 2])
    refine_shared_principal_points(model)
    principal_points = np.array([camera.params[2:] for camera in model.cameras.values()])  # [cameras, 2]
    if one_camera:
        np.testing.assert_allclose(principal_points[0], true_principal_point, atol=0.5)
        assert model.compute_mean_reprojection_error() < 0.1
    else:  # one photo cannot tell an offset principal point from a turn of the camera
        np.testing.assert_array_equal(principal_points, [[WIDTH / 2, HEIGHT / 2]] * len(model.cameras))


def shrink_part(model, names: list, point_ids: list, factor: float) -> None:
    """These photos and points scaled about the origin by `factor`, their projections unchanged
    (a part of the model that bundle adjustment shrank)."""
    for name in names:
        frame = model.frames[model.find_image_with_name(name).frame_id]
        pose = frame.rig_from_world
        frame.rig_from_world = pycolmap.Rigid3d(pose.rotation, factor * pose.translation)
    for point_id in point_ids:
        model.points3D[point_id].xyz = factor * model.points3D[point_id].xyz


def test_photos_at_another_scale_than_most_are_dropped_and_the_rest_scaled_back():
    rng = np.random.default_rng(6)
    model, points = exact_model(rng)
    most, few = [f"img_{i}.png" for i in range(6)], ["img_6.png", "img_7.png"]
    ids = add_points(model, points[:200], [{name: 0.0 for name in most}] * 150 + [{name: 0.0 for name in few}] * 50)
    shrink_part(model, most, ids[:150], 1e-5)  # the majority shrank, as in the theater draw
    reprojection = model.compute_mean_reprojection_error()
    drop_photos_at_another_scale(model)
    assert sorted(model.images[i].name for i in model.reg_image_ids()) == most
    centres = np.array([model.images[i].projection_center() for i in model.reg_image_ids()])
    assert 1.0 < np.ptp(centres, axis=0).max() < 100.0  # back to a normal extent (COLMAP's normalization: 10)
    assert model.compute_mean_reprojection_error() == pytest.approx(reprojection, abs=1e-6)


def test_a_model_at_one_scale_keeps_every_photo():
    rng = np.random.default_rng(7)
    model, points = exact_model(rng)
    add_points(model, points[:200], [{f"img_{i}.png": 0.0 for i in range(NUM_VIEWS)}] * 200)
    shrink_part(model, [f"img_{i}.png" for i in range(NUM_VIEWS)], list(model.points3D), 1e-5)  # small, but one scale
    drop_photos_at_another_scale(model)
    assert model.num_reg_images() == NUM_VIEWS
