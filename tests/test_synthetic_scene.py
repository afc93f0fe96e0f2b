"""Checks of the shipped synthetic demo scene `examples/theater/` and of its generator.

The scene is read the way the pipeline reads a COLMAP workspace: pycolmap for
the binary model, numpy for fused.ply(.vis), OpenCV for photos and masks.
"""

import json
import subprocess
import sys
from pathlib import Path

import cv2  # noqa: F401  (cv2 before pycolmap: pycolmap 4.2.1 first breaks PNG writes)
import numpy as np
import pycolmap
import pytest
import trimesh

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "examples" / "theater"
GENERATOR = REPO / "examples" / "make_synthetic_scene.py"
PLY_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4"),
                      ("red", "u1"), ("green", "u1"), ("blue", "u1")])


def read_image(path, flags=cv2.IMREAD_UNCHANGED):
    """cv2.imread that also works for non-ASCII file names."""
    return cv2.imdecode(np.fromfile(str(path), dtype=np.uint8), flags)


def read_fused_ply(path):
    raw = Path(path).read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode("ascii")
    assert "format binary_little_endian 1.0" in header
    properties = [line.split()[1:] for line in header.splitlines() if line.startswith("property")]
    expected = [["float", n] for n in ("x", "y", "z", "nx", "ny", "nz")]
    expected += [["uchar", c] for c in ("red", "green", "blue")]
    assert properties == expected
    count = int(next(line for line in header.splitlines() if line.startswith("element vertex")).split()[-1])
    vertices = np.frombuffer(raw[end:], dtype=PLY_DTYPE)
    assert len(vertices) == count
    return vertices


def read_fused_vis(path):
    """List of image-position arrays, one per fused point (COLMAP's binary .vis layout)."""
    raw = Path(path).read_bytes()
    count = int(np.frombuffer(raw[:8], dtype="<u8")[0])
    values = np.frombuffer(raw[8:], dtype="<u4")
    lists, cursor = [], 0
    while cursor < len(values):
        n = int(values[cursor])
        lists.append(values[cursor + 1: cursor + 1 + n])
        cursor += n + 1
    assert cursor == len(values)
    assert len(lists) == count
    return lists


def project(reconstruction, image, points):
    """Pixels [num, 2] of world points [num, 3] in an image, and whether they are in front of it."""
    cam = points @ image.cam_from_world().rotation.matrix().T + image.cam_from_world().translation
    camera = reconstruction.cameras[image.camera_id]
    return camera.img_from_cam(cam, check_cheirality=False), cam[:, 2] > 0


@pytest.fixture(scope="module")
def reconstruction():
    return pycolmap.Reconstruction(str(SCENE / "sparse" / "0"))


@pytest.fixture(scope="module")
def metadata():
    return json.loads((SCENE / "scene.json").read_text(encoding="utf-8"))


def test_sparse_model_has_expected_counts(reconstruction, metadata):
    image_files = sorted(p.name for p in (SCENE / "images").iterdir())
    assert reconstruction.num_images() == reconstruction.num_reg_images() == len(image_files) == 40
    assert reconstruction.num_cameras() == 40  # one camera per photo
    assert sorted(im.name for im in reconstruction.images.values()) == image_files
    assert 1000 <= reconstruction.num_points3D() <= 3000
    models = {camera.model.name for camera in reconstruction.cameras.values()}
    assert models == {"PINHOLE", "SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV"}
    assert any(not name.isascii() for name in image_files)
    assert any(" " in name for name in image_files)
    assert len(metadata["images"]) == 40


def test_sparse_points_reproject_onto_their_observations(reconstruction):
    errors = []
    for point3d_id, point in reconstruction.points3D.items():
        assert point.track.length() >= 2
        for element in point.track.elements:
            image = reconstruction.images[element.image_id]
            observation = image.points2D[element.point2D_idx]
            assert observation.point3D_id == point3d_id
            pixel, in_front = project(reconstruction, image, point.xyz[None])
            assert in_front[0]
            errors.append(np.linalg.norm(pixel[0] - observation.xy))
    assert max(errors) < 1.5
    assert 0.2 < np.mean(errors) < 1.0  # real, sub-pixel noise


def test_photos_match_their_cameras(reconstruction, metadata):
    for image in reconstruction.images.values():
        photo = read_image(SCENE / "images" / image.name)
        camera = reconstruction.cameras[image.camera_id]
        assert photo is not None, image.name
        assert photo.shape[:2] == (camera.height, camera.width)
        assert 160 <= max(photo.shape[:2]) <= 320
    assert {Path(im["name"]).suffix for im in metadata["images"]} == {".jpg", ".png"}


def test_photo_modes(metadata):
    names = [im["name"] for im in metadata["images"]]
    assert len(metadata["color_images"]) <= 0.15 * len(names)
    assert 1 <= len(metadata["color_images_showing_signature"]) <= 3
    for name in metadata["gray_images"]:
        assert read_image(SCENE / "images" / name).ndim == 2
    for name in metadata["gray_as_rgb_images"]:
        photo = read_image(SCENE / "images" / name).astype(int)
        assert photo.ndim == 3 and np.abs(photo - photo[..., :1]).max() <= 8  # JPEG may leak a little chroma
    for name in metadata["sepia_images"] + metadata["color_images"]:
        photo = read_image(SCENE / "images" / name).astype(int)
        assert photo.ndim == 3 and np.abs(photo - photo[..., :1]).mean() > 5


def test_fused_cloud_and_visibility(reconstruction):
    vertices = read_fused_ply(SCENE / "dense" / "fused.ply")
    vis = read_fused_vis(SCENE / "dense" / "fused.ply.vis")
    assert 30000 <= len(vertices) <= 60000
    assert len(vis) == len(vertices)
    num_registered = len(reconstruction.reg_image_ids())
    assert all(len(v) >= 2 and v.max() < num_registered for v in vis)
    normals = np.stack([vertices["nx"], vertices["ny"], vertices["nz"]], axis=1)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-3)


def test_dense_points_project_into_the_images_that_see_them(reconstruction):
    vertices = read_fused_ply(SCENE / "dense" / "fused.ply")
    vis = read_fused_vis(SCENE / "dense" / "fused.ply.vis")
    points = np.stack([vertices["x"], vertices["y"], vertices["z"]], axis=1).astype(np.float64)
    images_by_position = [reconstruction.images[i] for i in sorted(reconstruction.reg_image_ids())]
    sample = np.random.default_rng(0).choice(len(points), 500, replace=False)
    for index in sample:
        for position in vis[index]:
            image = images_by_position[position]
            camera = reconstruction.cameras[image.camera_id]
            pixel, in_front = project(reconstruction, image, points[index][None])
            assert in_front[0]
            assert -0.5 <= pixel[0, 0] <= camera.width + 0.5 and -0.5 <= pixel[0, 1] <= camera.height + 0.5


def test_masks(metadata):
    masks = sorted((SCENE / "masks").iterdir())
    assert len(masks) >= 0.15 * len(metadata["images"])
    assert sorted(m.name for m in masks) == sorted(f"{name}.png" for name in metadata["masked_images"])
    for mask_path in masks:
        mask = read_image(mask_path)
        photo = read_image(SCENE / "images" / mask_path.name[: -len(".png")])
        assert mask.dtype == np.uint8 and mask.ndim == 2
        assert mask.shape == photo.shape[:2]
        assert set(np.unique(mask)) == {0, 255}
        assert (mask == 255).mean() > 0.5


def red_chromaticity(colors: np.ndarray) -> np.ndarray:  # 8-bit rgb [..., 3] -> r / (r + g + b) [n]
    from cpast_studio.evaluation.mesh_metrics import chromaticity

    return chromaticity(colors.reshape(-1, 3) / 255)[:, 0]


def test_ground_truth_mesh(metadata):
    mesh = trimesh.load(SCENE / "gt_mesh.ply", process=False)
    colors = np.asarray(mesh.visual.vertex_colors)[:, :3]
    assert len(colors) == len(mesh.vertices) > 1000
    dome = red_chromaticity(colors) > 0.45
    assert dome.sum() > 200  # the terracotta dome
    extent = mesh.bounds[1] - mesh.bounds[0]
    assert metadata["building_width"] < np.linalg.norm(extent) < 10 * metadata["building_width"]


def test_ground_truth_keeps_only_the_surface_of_touching_parts():
    """Two boxes side by side and a third sunk into them: the ground truth is their union's
    surface, without the faces where they touch or that lie inside."""
    sys.path.insert(0, str(GENERATOR.parent))
    from make_synthetic_scene import exposed_faces
    from synthetic.materials import Material
    from synthetic.primitives import box

    stone = Material(base=(0.5, 0.5, 0.5))
    solids = [box([0, 0, 0], [2, 2, 2], material=stone), box([2, 0, 0], [4, 2, 2], material=stone),
              box([1, 0.5, 1], [3, 1.5, 3], material=stone)]
    meshes = [exposed_faces(solid.to_mesh(max_edge=0.5), solid, solids) for solid in solids]
    union_area = 2 * (4 * 2 + 4 * 2 + 2 * 2) + 4 * (2 * 1) - 2 * 1  # 4 x 2 x 2 block + the part above it
    assert sum(mesh.area for mesh in meshes) == pytest.approx(union_area)
    assert all(mesh.visual.vertex_colors.shape == (len(mesh.vertices), 4) for mesh in meshes)


def to_local(metadata, points):
    """Local metres (z up, ground at 0) of world points [n, 3]."""
    world = metadata["world_transform"]
    return (points - np.asarray(world["translation"])) / world["scale"] @ np.asarray(world["rotation"])


def test_ground_truth_has_no_underside_and_the_evaluation_box_holds_the_building(metadata):
    """No camera is below the ground, so the ground truth has no plaza underside; the evaluation
    box goes from the ground to the top of the building and leaves the far plaza out."""
    from cpast_studio.evaluation.crop_region import CropBox, read_eval_box

    mesh = trimesh.load(SCENE / "gt_mesh.ply", process=False)
    up = np.asarray(metadata["world_transform"]["up_direction_world"])
    below_ground = to_local(metadata, mesh.triangles_center)[:, 2] < -0.01
    assert below_ground.any() and not np.any(mesh.face_normals[below_ground] @ up < -0.5)  # plaza edges only
    eval_box = read_eval_box(SCENE / "scene.json")
    box = CropBox.from_json(eval_box, margin=0.01, source="test")  # the PLY stores float32
    above_ground = to_local(metadata, mesh.vertices)[:, 2] > 0.01
    assert box.contains(mesh.vertices[above_ground]).all()
    area_inside = mesh.area_faces[box.contains(mesh.triangles_center)].sum()
    assert area_inside < 0.5 * mesh.area  # the plaza reaches far beyond the building
    center_height = to_local(metadata, np.asarray([eval_box["center"]]))[0, 2]
    half_height = eval_box["half_extents"][2] / metadata["world_transform"]["scale"]
    assert center_height - half_height == pytest.approx(0.0, abs=1e-6)  # the box's floor is the ground


def test_the_colored_threshold_picks_out_the_dome_alone():
    """ns-eval-mesh's default "colored" part of the demo's ground truth is the red dome, not stone."""
    from cpast_studio.evaluation.mesh_metrics import chromaticity, sample_surface
    from cpast_studio.utils.colors import COLORED_THRESHOLD

    samples = sample_surface(trimesh.load(SCENE / "gt_mesh.ply", process=False), 20_000)
    colored = np.abs(chromaticity(samples.colors) - 1 / 3).sum(axis=1) > COLORED_THRESHOLD
    assert 0.005 < colored.mean() < 0.03  # the dome is about 1% of the surface
    assert (red_chromaticity(samples.colors[colored] * 255) > 0.45).all()


def test_ground_truth_colors_are_encoded_as_the_photos_are(metadata):
    """The dome's hue in the mesh is the hue the color photos show (sRGB), not linear albedo's:
    in linear RGB its red chromaticity is 0.75, in the photos about 0.55."""
    colors = np.asarray(trimesh.load(SCENE / "gt_mesh.ply", process=False).visual.vertex_colors)[:, :3]
    mesh_red = red_chromaticity(colors)
    mesh_dome = np.median(mesh_red[mesh_red > 0.45])
    for name in metadata["color_images_showing_signature"]:
        photo = cv2.imread(str(SCENE / "images" / name))[:, :, ::-1]
        photo_red = red_chromaticity(photo)
        assert abs(np.median(photo_red[photo_red > 0.45]) - mesh_dome) < 0.06, name


def test_world_frame_is_not_canonical(reconstruction, metadata):
    centroid = np.mean([p.xyz for p in reconstruction.points3D.values()], axis=0)
    assert np.linalg.norm(centroid) > 2 * metadata["building_width"]
    up = np.asarray(metadata["world_transform"]["up_direction_world"])
    assert abs(up[2]) < 0.99


def test_generator_runs_with_other_options(tmp_path):
    output = tmp_path / "chapel"
    command = [sys.executable, str(GENERATOR), "--output", str(output), "--scene", "chapel", "--seed", "3",
               "--num-views", "6", "--dense-points", "1500", "--sparse-points", "200", "--supersample", "1"]
    subprocess.run(command, check=True, capture_output=True, timeout=120)
    reconstruction = pycolmap.Reconstruction(str(output / "sparse" / "0"))
    assert reconstruction.num_images() == 6 and reconstruction.num_points3D() > 100
    vertices = read_fused_ply(output / "dense" / "fused.ply")
    assert len(read_fused_vis(output / "dense" / "fused.ply.vis")) == len(vertices) > 1000
    metadata = json.loads((output / "scene.json").read_text(encoding="utf-8"))
    assert metadata["scene"] == "chapel" and metadata["seed"] == 3
    assert len(list((output / "images").iterdir())) == 6
    gt_colors = trimesh.load(output / "gt_mesh.ply", process=False).visual.vertex_colors[:, :3] / 255
    from cpast_studio.evaluation.mesh_metrics import chromaticity
    from cpast_studio.utils.colors import COLORED_THRESHOLD

    colored = np.abs(chromaticity(gt_colors) - 1 / 3).sum(axis=1) > COLORED_THRESHOLD
    assert colored.any() and (gt_colors[colored, 1] > gt_colors[colored, 0]).all()  # the green copper spire


def test_heritage_recon_layout_has_their_files(heritage_scene):
    """`--layout heritage-recon`: the folder as NeuralRecon-W ships a scene, read here with plain
    csv / yaml / numpy / pycolmap."""
    import csv

    import yaml

    metadata = json.loads((heritage_scene / "scene.json").read_text(encoding="utf-8"))
    assert not (heritage_scene / "images").exists() and not (heritage_scene / "sparse").exists()
    model = pycolmap.Reconstruction(str(heritage_scene / "dense" / "sparse"))
    names = sorted(image.name for image in model.images.values())
    assert sorted(p.name for p in (heritage_scene / "dense" / "images").iterdir()) == names
    with open(heritage_scene / "theater.tsv", newline="", encoding="utf-8") as file:
        rows = list(csv.DictReader(file, delimiter="\t"))
    assert list(rows[0]) == ["filename", "id", "split", "dataset"]
    assert sorted(row["filename"] for row in rows) == sorted(set(names) - {metadata["heritage_recon_left_out"]})
    assert {row["split"] for row in rows} == {"train", "test"} and {row["dataset"] for row in rows} == {"theater"}
    image_ids = {image.name: image_id for image_id, image in model.images.items()}
    assert any(int(row["id"]) != image_ids[row["filename"]] for row in rows)  # pseudo ids, as theirs

    config = yaml.safe_load((heritage_scene / "config.yaml").read_text())
    assert {"name", "origin", "radius", "eval_bbx", "voxel_size", "min_track_length", "sfm2gt"} <= set(config)
    sfm2gt = np.asarray(config["sfm2gt"])
    world = metadata["world_transform"]
    assert np.linalg.det(sfm2gt[:3, :3]) ** (1 / 3) == pytest.approx(1 / world["scale"])  # to metres
    assert np.abs(sfm2gt[:3, 3]).max() > 1e5  # a georeference-sized offset


def test_heritage_recon_semantic_maps_label_the_occluders_in_ade20k(heritage_scene):
    metadata = json.loads((heritage_scene / "scene.json").read_text(encoding="utf-8"))
    person, car, sky, building = 12, 20, 2, 1  # ADE20K's 150-class order
    for image in metadata["images"]:
        labels = np.load(heritage_scene / "semantic_maps" / f"{image['name'].split('.')[0]}.npz")["arr_0"]
        assert labels.shape == (image["height"], image["width"]) and np.issubdtype(labels.dtype, np.integer)
        assert {sky, building} <= set(np.unique(labels).tolist())
        occluders = {person if "person" in image["occluders"] else car} if image["occluders"] else set()
        assert set(np.unique(labels).tolist()) & {person, car} == occluders


def test_heritage_recon_lidar_is_points_in_the_gt_frame_around_the_building(heritage_scene):
    """theater.ply: double-precision points only; sfm2gt maps the gt mesh (COLMAP frame) onto them
    to their 1 cm noise, and the eval box holds most of them."""
    import yaml
    from scipy.spatial import cKDTree

    raw = (heritage_scene / "theater.ply").read_bytes()
    header = raw[: raw.index(b"end_header\n")].decode("ascii")
    assert "property double x" in header and "element face" not in header
    lidar = trimesh.load(heritage_scene / "theater.ply", process=False)
    assert isinstance(lidar, trimesh.PointCloud)
    config = yaml.safe_load((heritage_scene / "config.yaml").read_text())
    sfm2gt, box = np.asarray(config["sfm2gt"]), np.asarray(config["eval_bbx"])
    mesh = trimesh.load(heritage_scene / "gt_mesh.ply", process=False)
    in_gt = trimesh.sample.sample_surface(mesh, 20000, seed=0)[0] @ sfm2gt[:3, :3].T + sfm2gt[:3, 3]
    near_building = np.all((in_gt >= box[0]) & (in_gt <= box[1]), axis=1)
    distances, _ = cKDTree(lidar.vertices).query(in_gt[near_building])
    assert np.median(distances) < 0.1 and np.quantile(distances, 0.99) < 0.3  # 0.1 m spacing, 1 cm noise
    inside = np.all((lidar.vertices >= box[0]) & (lidar.vertices <= box[1]), axis=1)
    assert 0.5 < inside.mean() < 1.0  # the scan reaches a little beyond the box


def test_vis_writer_of_equal_lists_writes_what_the_list_writer_writes(tmp_path):
    sys.path.insert(0, str(REPO / "examples"))
    from synthetic.colmap_writer import write_fused_vis

    lists = np.random.default_rng(0).integers(0, 50, (11, 3)).astype(np.uint32)  # [points, images per point]
    write_fused_vis(tmp_path / "array.vis", lists, chunk_points=4)  # chunks of 4, 4, 3 points
    write_fused_vis(tmp_path / "lists.vis", [row for row in lists])
    assert (tmp_path / "array.vis").read_bytes() == (tmp_path / "lists.vis").read_bytes()
    words = np.fromfile(tmp_path / "array.vis", dtype="<u4", offset=8).reshape(11, 4)
    assert int(np.fromfile(tmp_path / "array.vis", dtype="<u8", count=1)[0]) == 11
    assert (words[:, 0] == 3).all() and np.array_equal(words[:, 1:], lists)
