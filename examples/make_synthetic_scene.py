"""Generate a synthetic archival-photo scene of a historical building, in COLMAP layout.

The building (a domed "theater" or a "chapel" with a bell tower) is made of
analytic primitives, so the photos are ray-cast exactly: varied cameras
(PINHOLE, SIMPLE_PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, rendered through
their distortion), sizes, lighting and exposure; most photos grey, grey-as-RGB
or sepia, a few in colour; passers-by and cars in front of some photos, with
masks. Written workspace:

    images/<name>                       photos (.jpg / .png, 1 or 3 channels)
    masks/<name>.png                    255 keep, 0 occluder (masked photos only)
    sparse/0/{cameras,images,points3D,rigs,frames}.bin   COLMAP binary model with tracks
    dense/fused.ply, dense/fused.ply.vis, dense/sparse/  COLMAP-fusion-like dense cloud
    gt_mesh.ply                         ground-truth surface of building + plaza, per-vertex albedo (sRGB)
    scene.json                          metadata: world transform, building width, evaluation box, photo styles

Everything is in one random similarity-transformed "world" frame, like a
real SfM result. `--layout heritage-recon` writes the scene as NeuralRecon-W's
Heritage-Recon scenes are distributed instead (synthetic/heritage_recon.py: tsv
split, config.yaml, semantic maps, a georeferenced LiDAR-like point cloud).
Usage:

    python examples/make_synthetic_scene.py --output examples/theater --scene theater --seed 0
    python examples/make_synthetic_scene.py --output /tmp/theater_hr --layout heritage-recon --gray-fraction 0

A photo set for ns-process-data (SfM), like a folder of archival scans (docs/sfm.md):

    python examples/make_synthetic_scene.py --output scans --scene town_hall --textured \
        --photo-size 800 1600 --supersample 1 --photos-only

--photos-only writes scans/photos/ (the photos, and masks/ of the masked ones) and keeps the
truth apart in scans/truth/ (sparse/0 with the true cameras and poses, gt_mesh.ply, scene.json).
"""

import argparse
import json
import sys
import time
from pathlib import Path

import cv2  # noqa: F401  (import cv2 before pycolmap, or PNG writes can crash with pycolmap 4.2.1)
import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))

from synthetic.buildings import BUILDINGS  # noqa: E402
from synthetic.colmap_writer import (  # noqa: E402
    WorldTransform, copy_model, write_fused_ply, write_fused_vis, write_photo, write_sparse_model)
from synthetic.heritage_recon import write_heritage_recon  # noqa: E402
from synthetic.observations import dense_cloud, sparse_cloud  # noqa: E402
from synthetic.occluders import place_occluder  # noqa: E402
from synthetic.render import develop, render_view, sample_lighting, sample_style  # noqa: E402
from synthetic.scans import develop_scan, sample_scan_style  # noqa: E402
from synthetic.views import sample_views  # noqa: E402
from synthetic.weathering import weather_building  # noqa: E402

SPECIAL_NAMES = {"theater": "Théâtre 1908", "chapel": "Chapelle Saint-Éloi 1895", "town_hall": "Hôtel de Ville 1882"}
SIGNATURE_VISIBLE = 0.003  # fraction of a photo's pixels showing the signature part to count as "visible"


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--output", type=Path, required=True, help="workspace folder to write")
    parser.add_argument("--scene", choices=sorted(BUILDINGS), default="theater")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-views", type=int, default=40)
    parser.add_argument("--gray-fraction", type=float, default=0.9, help="fraction of monochrome photos")
    parser.add_argument("--occluded-fraction", type=float, default=0.25, help="fraction of photos with occluders")
    parser.add_argument("--dense-points", type=int, default=30000)
    parser.add_argument("--sparse-points", type=int, default=1500)
    parser.add_argument("--supersample", type=int, default=2, help="rays per pixel along each axis")
    parser.add_argument("--photo-size", type=int, nargs=2, default=(160, 320), metavar=("MIN", "MAX"),
                        help="range of the photos' longest side in px")
    parser.add_argument("--azimuth-span", type=float, default=230.0,
                        help="degrees around the front the photos are taken from (close-ups within 120)")
    parser.add_argument("--one-camera", action="store_true",
                        help="every photo from one camera (one size, focal length and distortion), as one photographer's set")
    parser.add_argument("--textured", action="store_true",
                        help="weathered stone, signs and window frames, developed as film scans (for SfM)")
    parser.add_argument("--photos-only", action="store_true",
                        help="OUTPUT/photos (photos, masks/) and OUTPUT/truth (sparse/0, gt_mesh.ply, scene.json), no dense points")
    parser.add_argument("--layout", choices=["colmap", "heritage-recon"], default="colmap",
                        help="a COLMAP workspace, or a scene folder as NeuralRecon-W's Heritage-Recon ships them")
    args = parser.parse_args(argv)
    if args.photos_only and args.layout != "colmap":
        parser.error("--photos-only writes a folder of photos with the truth apart; it has no --layout")
    return args


def choose_occluded_views(rng, views, fraction):
    """Indices of views getting occluders, ground-level views first."""
    count = int(round(len(views) * fraction))
    ground = [i for i, v in enumerate(views) if not v.elevated]
    elevated = [i for i, v in enumerate(views) if v.elevated]
    chosen = rng.permutation(ground).tolist()[:count]
    return set(chosen + rng.permutation(elevated).tolist()[: count - len(chosen)])


def choose_modes(rng, signature_fractions, gray_fraction):
    """Photo mode per view: few colour photos (only 2-3 showing the signature part), the rest monochrome."""
    num_views = len(signature_fractions)
    num_color = int(round(num_views * (1 - gray_fraction)))
    showing = [i for i in rng.permutation(num_views) if signature_fractions[i] > SIGNATURE_VISIBLE]
    num_showing = min(num_color, len(showing), 2 if num_color <= 4 else 3)
    color = showing[:num_showing]
    hidden_first = [i for i in np.argsort(signature_fractions, kind="stable") if i not in color]
    color += hidden_first[: num_color - num_showing]
    gray = [i for i in rng.permutation(num_views) if i not in color]
    num_tinted = max(1, round(0.2 * len(gray))) if len(gray) >= 3 else 0
    modes = ["gray"] * num_views
    for i in color:
        modes[i] = "color"
    for i in gray[:num_tinted]:
        modes[i] = "sepia"
    for i in gray[num_tinted: 2 * num_tinted]:
        modes[i] = "gray_rgb"
    return modes


def image_names(scene, styles):
    """img_000.jpg, ... with one non-ASCII name with spaces and one more name with a space."""
    names = [f"img_{i:03d}.{style.file_format}" for i, style in enumerate(styles)]
    if len(names) >= 2:
        names[1] = f"{SPECIAL_NAMES[scene]}.{styles[1].file_format}"
        middle = len(names) // 2
        names[middle] = f"carte postale {middle:03d}.{styles[middle].file_format}"
    return names


def occluder_mask(coverage):
    """uint8 [H, W]: 0 where any part of a pixel shows an occluder (dilated by 2 px), 255 elsewhere."""
    occluded = (coverage > 0).astype(np.uint8)
    occluded = cv2.dilate(occluded, np.ones((5, 5), np.uint8))
    return np.where(occluded > 0, 0, 255).astype(np.uint8)


HIDDEN_PROBE = 0.02
"""Metres off a face's centre, along its normal, where ground_truth_mesh looks for another solid."""


def ground_truth_mesh(building, world):
    """The building's and plaza's surface in the world frame, per-vertex albedo (sRGB).

    Only what a photo can see, as in a scan of the building: each part is meshed watertight, then
    its faces that lie inside or against another part are dropped (the body's underside on the
    plinth, the dome's base on the drum: 56% of the theater's building area), and so is the
    plaza's underside (every camera is above the ground; a third of the theater's ground truth
    near the building). No reconstruction can have those faces: they would only lower recall."""
    parts = [above_ground(exposed_faces(solid.to_mesh(max_edge=3.0 if solid.part == "plaza" else 0.8),
                                        solid, building.solids), solid)
             for solid in building.solids]
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts])
    vertices = world.points(np.concatenate([p.vertices for p in parts]))
    faces = np.concatenate([p.faces + offset for p, offset in zip(parts, offsets)])
    colors = np.concatenate([p.visual.vertex_colors for p in parts])
    return trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)


def exposed_faces(mesh, solid, solids):
    """The faces of `solid`'s mesh whose outside, HIDDEN_PROBE off the face, is in no other solid."""
    outside = mesh.triangles_center + HIDDEN_PROBE * mesh.face_normals  # [num_faces, 3]
    hidden = np.any([other.contains(outside) for other in solids if other is not solid], axis=0)
    mesh.update_faces(~hidden)
    mesh.remove_unreferenced_vertices()
    return mesh


def above_ground(mesh, solid):
    """The plaza's mesh without its underside (faces facing down); other parts unchanged."""
    if solid.part == "plaza":
        mesh.update_faces(mesh.face_normals[:, 2] > -0.5)
        mesh.remove_unreferenced_vertices()
    return mesh


def evaluation_box(building, world):
    """The building's box from the ground (z = 0) to its top, in the world frame: the region
    ns-eval-mesh scores (plus its crop margin), as NeuralRecon-W's per-scene evaluation box.
    center [3] and half_extents [3] in world units, axes [3, 3]: rows are the box's x, y, z."""
    points = np.concatenate([s.hull_points for s in building.building_solids])
    lo, hi = points.min(axis=0), points.max(axis=0)
    lo[2] = min(lo[2], 0.0)
    return {"center": world.points(((lo + hi) / 2)[None])[0].tolist(), "axes": world.rotation.T.tolist(),
            "half_extents": (world.scale * (hi - lo) / 2).tolist(),
            "description": "the building's bounding box from the ground to its top (local frame axes)"}


def building_bounds(building, margin=2.0):
    points = np.concatenate([s.hull_points for s in building.building_solids])
    return points.min(axis=0) - margin, points.max(axis=0) + margin


def render_photos(args, rng, building, views):
    """Render, choose modes, develop; returns occluders, photos, styles, masks and per-view info."""
    occluded = choose_occluded_views(rng, views, args.occluded_fraction)
    occluders = [place_occluder(rng, view, building) if i in occluded else [] for i, view in enumerate(views)]
    lightings = [sample_lighting(rng) for _ in views]
    renderings = [render_view(view, building.solids, occ, light, building.signature_part, args.supersample)
                  for view, occ, light in zip(views, occluders, lightings)]
    signature_fractions = np.array([r.signature_coverage.mean() for r in renderings])
    modes = choose_modes(rng, signature_fractions, args.gray_fraction)
    if args.textured:
        styles = [sample_scan_style(rng, mode, max(view.width, view.height)) for mode, view in zip(modes, views)]
        photos = [develop_scan(r.radiance, style, rng) for r, style in zip(renderings, styles)]
    else:
        styles = [sample_style(rng, mode) for mode in modes]
        photos = [develop(r.radiance, style, rng) for r, style in zip(renderings, styles)]
    masks = [occluder_mask(r.occluder_coverage) if r.occluder_coverage.any() else None for r in renderings]
    return occluders, photos, styles, masks, lightings, signature_fractions


def write_photos(images, masks_folder, names, photos, styles, masks):
    images.mkdir(parents=True, exist_ok=True)
    for name, photo, style, mask in zip(names, photos, styles, masks):
        write_photo(images / name, photo, style.file_format, style.jpeg_quality)
        if mask is not None:
            masks_folder.mkdir(exist_ok=True)
            write_photo(masks_folder / f"{name}.png", mask, "png")


def scene_metadata(args, building, world, views, names, styles, masks, lightings, occluders, signature_fractions):
    lo, hi = building.horizontal_bbox()
    modes = ("color", "gray", "gray_rgb", "sepia")
    by_mode = {mode: [n for n, s in zip(names, styles) if s.mode == mode] for mode in modes}
    images = []
    per_view = zip(views, names, styles, masks, lightings, occluders, signature_fractions)
    for view, name, style, mask, light, occ, fraction in per_view:
        images.append({
            "name": name, "image_id": view.image_id, "camera_model": view.camera.model.name,
            "width": view.width, "height": view.height, "kind": view.kind, "elevated": view.elevated,
            "mode": style.mode, "channels": 1 if style.mode == "gray" else 3, "has_mask": mask is not None,
            "occluders": sorted({s.part for s in occ}), "signature_pixel_fraction": round(float(fraction), 5),
            "style": style.to_json(), "lighting": light.to_json(),
        })
    return {
        "scene": args.scene,
        "seed": args.seed,
        "units": "world units of the COLMAP model; the local frame is in metres (z up, facade towards -y)",
        "building_width": float(world.scale * np.max(hi - lo)),
        "building_width_local_m": float(np.max(hi - lo)),
        "building_bbox_local": {"min_xy": lo.tolist(), "max_xy": hi.tolist()},
        "eval_box": evaluation_box(building, world),
        "signature_part": building.signature_part,
        "signature_description": building.signature_description,
        "world_transform": world.to_json(),
        "color_images": by_mode["color"],
        "gray_images": by_mode["gray"],
        "gray_as_rgb_images": by_mode["gray_rgb"],
        "sepia_images": by_mode["sepia"],
        "color_images_showing_signature": [n for n, s, f in zip(names, styles, signature_fractions)
                                           if s.mode == "color" and f > SIGNATURE_VISIBLE],
        "masked_images": [n for n, m in zip(names, masks) if m is not None],
        "exposure": {n: round(s.exposure, 4) for n, s in zip(names, styles)},
        "images": images,
    }


def write_dense_points(output, rng, args, views, building, occluders, photos, width_m, bounds, world):
    """dense/sparse (the model's copy) and dense/fused.ply(.vis), as COLMAP's fusion writes them."""
    copy_model(output / "sparse" / "0", output / "dense" / "sparse")
    dense = dense_cloud(rng, views, building.solids, occluders, photos, args.dense_points,
                        noise_std=0.002 * width_m, outlier_fraction=0.005, bounds=bounds)
    fused = output / "dense" / "fused.ply"
    write_fused_ply(fused, world.points(dense.points), world.directions(dense.normals), dense.colors)
    write_fused_vis(output / "dense" / "fused.ply.vis", dense.view_lists)


def main(argv=None):
    args = parse_args(argv)
    start = time.time()
    output = args.output
    streams = np.random.default_rng(args.seed).spawn(7)
    rng_world, rng_views, rng_photos, rng_dense, rng_sparse, rng_model, rng_texture = streams
    building = BUILDINGS[args.scene]()
    if args.textured:
        weather_building(building, rng_texture)
    lo, hi = building.horizontal_bbox()
    world = WorldTransform.sample(rng_world, float(np.max(hi - lo)))
    views = sample_views(rng_views, building, args.num_views, args.photo_size, args.azimuth_span, args.one_camera)
    occluders, photos, styles, masks, lightings, signature_fractions = render_photos(args, rng_photos, building, views)
    names = image_names(args.scene, styles)
    images, masks_folder, truth = ((output / "photos", output / "photos" / "masks", output / "truth") if args.photos_only
                                   else (output / "images", output / "masks", output))
    write_photos(images, masks_folder, names, photos, styles, masks)
    print(f"rendered {len(views)} photos in {time.time() - start:.1f}s")

    width_m = float(np.max(hi - lo))
    bounds = building_bounds(building)
    sparse = sparse_cloud(rng_sparse, views, building.solids, occluders, photos, args.sparse_points,
                          pixel_noise=0.5, outlier_fraction=0.015, bounds=bounds)
    write_sparse_model(truth / "sparse" / "0", views, names, world, sparse, rng_model)
    if not args.photos_only:
        write_dense_points(output, rng_dense, args, views, building, occluders, photos, width_m, bounds, world)
    print(f"wrote {len(sparse.points)} sparse points{'' if args.photos_only else ' and the dense points'} at {time.time() - start:.1f}s")

    gt_mesh = ground_truth_mesh(building, world)
    gt_mesh.export(truth / "gt_mesh.ply")
    metadata = scene_metadata(args, building, world, views, names, styles, masks, lightings, occluders,
                              signature_fractions)
    if args.layout == "heritage-recon":
        metadata["heritage_recon_left_out"] = write_heritage_recon(output, args.scene, args.seed, building, world, views,
                                                                   names, occluders, masks, gt_mesh)
    (truth / "scene.json").write_text(json.dumps(metadata, indent=1, ensure_ascii=False), encoding="utf-8")
    print(f"done in {time.time() - start:.1f}s: {output}")


if __name__ == "__main__":
    main()
