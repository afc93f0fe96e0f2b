"""A generated scene rewritten in NeuralRecon-W's Heritage-Recon layout (their benchmark's):

    <scene>.tsv                 filename, id, split, dataset (ids are pseudo ids, not COLMAP's)
    config.yaml                 origin, radius (SfM frame), eval_bbx (gt frame), voxel_size,
                                min_track_length, sfm2gt, in their flow-style YAML
    dense/images/, dense/sparse/   the photos and the COLMAP model (moved from images/, sparse/0)
    dense/fused.ply(.vis)       the dense points, as before
    semantic_maps/<stem>.npz    ADE20K labels per pixel at the photo's size (arr_0, int64)
    <scene>.ply                 LiDAR-like ground truth: points only, double precision, in a
                                metric frame with a georeference-sized offset (UTM-like metres)

One photo of the model is not in the tsv (as photos dropped from the benchmark); masks/ goes; gt_mesh.ply and scene.json stay, so the
scene can also be scored with ns-eval-mesh's own protocol in the COLMAP frame.
"""

import shutil
from pathlib import Path

import numpy as np
import trimesh

from .primitives import cast_rays

ADE20K = {"building": 1, "sky": 2, "road": 6, "person": 12, "car": 20}
"""ADE20K ids (its 150-class order) of what the generated photos show."""
LIDAR_SPACING = 0.1
"""Metres between LiDAR points on average (NeuralRecon-W's Brandenburg Gate gt: 0.02 m, subsampled)."""
LIDAR_NOISE = 0.01
"""Metres of range noise (a terrestrial scanner's)."""
LIDAR_MARGIN = 5.0
"""Metres of surroundings scanned around the building."""
GEOREFERENCE = np.array([389_000.0, 5_819_000.0, 34.0])
"""About where UTM zone 33N puts Berlin: easting, northing and height in metres."""
MIN_TRACK_LENGTH = 3
"""config.yaml's min_track_length: the generated SfM points are seen by 2 to 21 of the 40 photos (median 9)."""
VOXEL_SIZE_M = 1.0
"""config.yaml's voxel_size in metres (written in SfM units); NeuralRecon-W's Brandenburg Gate: 0.25 SfM units."""


def write_heritage_recon(output, scene, seed, building, world, views, names, occluders, masks, gt_mesh):
    """Turn the COLMAP workspace at `output` into a Heritage-Recon scene folder (see above)."""
    output = Path(output)
    rng = np.random.default_rng([seed, 17])
    (output / "dense").mkdir(exist_ok=True)
    shutil.move(str(output / "images"), str(output / "dense" / "images"))
    shutil.rmtree(output / "sparse")  # dense/sparse holds the same model
    shutil.rmtree(output / "masks", ignore_errors=True)  # the semantic maps say the same
    left_out = names[-1] if len(names) >= 4 else None  # in the model and dense/images, not in the tsv
    write_semantic_maps(output / "semantic_maps", building, views, names, occluders, masks)
    write_tsv(output / f"{scene}.tsv", [n for n in names if n != left_out], scene, rng)
    gt_from_local = georeference(rng)
    sfm2gt = gt_from_local @ np.linalg.inv(world.matrix())
    eval_bbx = gt_box(*building_box(building), gt_from_local)
    write_scene_config(output / "config.yaml", scene, world, building_box(building), eval_bbx, sfm2gt)
    mesh_in_gt = trimesh.Trimesh(gt_mesh.vertices @ sfm2gt[:3, :3].T + sfm2gt[:3, 3], gt_mesh.faces, process=False)
    write_point_ply(output / f"{scene}.ply", lidar_points(mesh_in_gt, eval_bbx, rng))
    return left_out


def building_box(building):
    """Local (lo [3], hi [3]) of the building from the ground (z = 0) to its top."""
    points = np.concatenate([s.hull_points for s in building.building_solids])
    lo, hi = points.min(axis=0), points.max(axis=0)
    lo[2] = min(lo[2], 0.0)
    return lo, hi


def gt_box(lo, hi, gt_from_local):
    """[2, 3]: the axis-aligned box, in the gt frame, around the local box (lo, hi)."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    in_gt = corners @ gt_from_local[:3, :3].T + gt_from_local[:3, 3]
    return np.stack([in_gt.min(axis=0), in_gt.max(axis=0)])


def georeference(rng):
    """4 x 4 gt_from_local: a turn about the vertical and a UTM-like offset, metres (scale 1)."""
    yaw = rng.uniform(0, 2 * np.pi)
    matrix = np.eye(4)
    matrix[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    matrix[:3, 3] = GEOREFERENCE + rng.uniform(-500, 500, 3) * [1, 1, 0.01]
    return matrix


def semantic_map(view, solids, occluders, mask):
    """int64 [H, W] ADE20K labels: sky, road (the plaza), building, and person / car where the
    photo's mask marks its occluder (dilated, as a segmentation network's labels bleed)."""
    origins, dirs = view.pixel_rays(1)
    _, solid_index, _ = cast_rays(list(solids), origins, dirs)
    parts = [solid.part for solid in solids]
    labels = np.full(len(origins), ADE20K["sky"], dtype=np.int64)
    hit = solid_index >= 0
    labels[hit] = [ADE20K["road"] if parts[i] == "plaza" else ADE20K["building"] for i in solid_index[hit]]
    labels = labels.reshape(view.height, view.width)
    if mask is not None and occluders:
        labels[mask == 0] = ADE20K[occluders[0].part]
    return labels


def write_semantic_maps(folder, building, views, names, occluders, masks):
    folder.mkdir(parents=True, exist_ok=True)
    for view, name, occluder, mask in zip(views, names, occluders, masks):
        labels = semantic_map(view, building.solids, occluder, mask)
        np.savez_compressed(folder / f"{name.split('.')[0]}.npz", labels)  # prepare_semantic_maps.py's name


def write_tsv(path, names, scene, rng):
    """Heritage-Recon's split file: a tenth of the photos (one at least) for test, pseudo ids."""
    test = set(rng.choice(len(names), size=max(1, round(0.1 * len(names))), replace=False).tolist())
    ids = rng.permutation(len(names))
    lines = ["filename\tid\tsplit\tdataset"]
    lines += [f"{name}\t{ids[i]}\t{'test' if i in test else 'train'}\t{scene}" for i, name in enumerate(names)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def write_scene_config(path, scene, world, building_bounds, eval_bbx, sfm2gt):
    """config.yaml as NeuralRecon-W writes it: a flow mapping, with comments. The scene sphere
    holds the building's box (local bounds) with 10% to spare."""
    lo, hi = building_bounds
    origin = world.points(((lo + hi) / 2)[None])[0]
    radius = 1.1 * world.scale * np.linalg.norm(hi - lo) / 2

    def row(values):
        return "[" + ", ".join(repr(float(v)) for v in values) + "]"

    text = "\n".join([
        "{",
        f"    name: {scene}, # scene name",
        f"    origin: {row(origin)},",
        f"    radius: {float(radius)!r},",
        f"    eval_bbx: [{row(eval_bbx[0])}, {row(eval_bbx[1])}],",
        f"    voxel_size: {float(VOXEL_SIZE_M * world.scale)!r},",
        f"    min_track_length: {MIN_TRACK_LENGTH},",
        "    # The SfM frame to the LiDAR's (metres, georeferenced)",
        "    sfm2gt: [" + ",\n            ".join(row(r) for r in sfm2gt) + "],",
        "}",
    ])
    path.write_text(text + "\n", encoding="utf-8")


def lidar_points(mesh_in_gt, eval_bbx, rng):
    """[n, 3] points on the gt surface (gt frame) within LIDAR_MARGIN of the evaluation box,
    LIDAR_SPACING apart on average, with range noise."""
    centers = mesh_in_gt.triangles_center
    inside = np.all((centers >= eval_bbx[0] - LIDAR_MARGIN) & (centers <= eval_bbx[1] + LIDAR_MARGIN), axis=1)
    region = mesh_in_gt.submesh([np.flatnonzero(inside)], append=True)
    count = int(region.area / LIDAR_SPACING**2)
    points, _ = trimesh.sample.sample_surface(region, count, seed=int(rng.integers(2**31)))
    return points + rng.normal(scale=LIDAR_NOISE, size=points.shape)


def write_point_ply(path, points):
    """binary_little_endian PLY of double x, y, z only (a LiDAR export's precision)."""
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n"
    header += "property double x\nproperty double y\nproperty double z\nend_header\n"
    Path(path).write_bytes(header.encode("ascii") + np.ascontiguousarray(points, dtype="<f8").tobytes())
