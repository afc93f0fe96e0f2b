"""Incremental mapping of an archival photo set: COLMAP's mapper, its largest model kept, and
the photos it posed where their own verified matches disagree taken out again, a wrongly joined
group of them at once, and those posed at another scale than the rest; then the model's tracks
completed (track_completion.py).

Repetitive facades (rows of windows, courses of ashlar) give photo pairs whose verified matches
are consistent but wrong (one window over): COLMAP's mapper can register a photo on them, and
its reprojection errors do not show it, as bundle adjustment fitted it to those matches. The
photo's other verified pairs do show it (docs/sfm.md). A side of a symmetric building posed onto
another as a block hangs on one photo of the rest, and overlaps, in the model, photos whose
matches with it do not confirm it.
"""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path
from typing import Dict, List, Tuple

import numpy as np

from cpast_dataparser.process_data import track_completion
from cpast_dataparser.process_data.covisibility import observed_points, posed_onto_others
from cpast_dataparser.process_data.pair_agreement import (agreeing_links, blocks_hanging_on_one_photo, confirmed_pairs, linked_groups,
                                                          pair_agreement, shares_by_image, strong_pairs, verified_pairs)
from cpast_dataparser.process_data.photos import Photo
from cpast_studio.utils.errors import CpastUserError
from cpast_studio.utils.pycolmap_import import pycolmap

MIN_REGISTERED_PHOTOS = 2
"""Fewer posed photos is no model; more would discard the small models archival sets can give."""
RANDOM_SEED = 0
"""Fixed, so that the same photos give the same model."""
MIN_PHOTOS_PER_PRINCIPAL_POINT = 10
"""Posed photos a camera needs for its principal point to be refined: one photo cannot pin it, one
lens's many photos can (docs/sfm.md, 2026-12-24)."""
MAX_DEPTH_RATIO = 100.0
"""A posed photo whose sparse points lie this many times nearer or farther than the median photo's
is in a part of the model that bundle adjustment shrank or blew up: one theater draw held 33 photos
within 1e-4 units of each other and 6 at 10-20 units, joined by a few tracks (docs/sfm.md,
2026-12-24 (late)); right photos of a building differ by a few times."""
MIN_AGREEMENT = 0.6
"""A posed photo whose strong verified pairs with the other posed photos agree with the model less
than this is dropped: on the textured theater correct poses agree with 61-100% of them, wrong
ones with a quarter to a half (docs/sfm.md)."""


def map_photos(database: Path, photos_folder: Path, work_dir: Path, photos: List[Photo]):
    """The model with the most posed photos, without the photos its verified pairs contradict, its
    tracks completed."""
    models = pycolmap.incremental_mapping(database, photos_folder, work_dir / "models", _options())
    largest = max(models.values(), key=lambda model: model.num_reg_images(), default=None)
    if largest is None or largest.num_reg_images() < MIN_REGISTERED_PHOTOS:
        raise CpastUserError(
            f"{photos_folder}: COLMAP could not pose any two of the {len(photos)} photos (too few features matched "
            "between them); it needs photos of the same building from overlapping viewpoints.")
    if len(models) > 1:
        print(f"  {len(models)} separate models; the largest, with {largest.num_reg_images()} photos, is kept")
    checked = drop_disagreeing_photos(drop_photos_at_another_scale(largest), verified_pairs(database))
    return refine_shared_principal_points(complete_tracks(checked, photos))


def drop_photos_at_another_scale(model):
    """`model` without the posed photos whose sparse points lie MAX_DEPTH_RATIO times nearer or
    farther than the median photo's, scaled back to a normal extent if any was dropped."""
    depths = {}  # name: median depth of the photo's sparse points
    for name, points in observed_points(model).items():
        if len(points):
            pose = np.asarray(model.find_image_with_name(name).cam_from_world().matrix())  # [3, 4]
            depths[name] = float(np.median(points @ pose[2, :3] + pose[2, 3]))
    typical = float(np.median(list(depths.values()))) if depths else 0.0
    off = sorted(name for name, depth in depths.items() if not typical / MAX_DEPTH_RATIO <= depth <= typical * MAX_DEPTH_RATIO)
    if not off or len(off) > model.num_reg_images() - MIN_REGISTERED_PHOTOS:
        return model
    for name in off:
        model.deregister_frame(model.find_image_with_name(name).frame_id)
    _filter_points(model)
    model.normalize()  # the photos kept may be the part that shrank
    print(f"warning: {len(off)} photo(s) posed at another scale than the rest of the model (their points over "
          f"{MAX_DEPTH_RATIO:.0f} times nearer or farther), left out: " + ", ".join(off), file=sys.stderr)
    return model


def complete_tracks(model, photos: List[Photo]):
    """`model` with its sparse points looked for in the posed photos that miss them
    (track_completion.py), bundle-adjusted after each round."""
    by_name = {photo.name: photo for photo in photos}
    added = []
    for _ in range(track_completion.ROUNDS):
        added.append(track_completion.add_observations(model, by_name))
        if added[-1] == 0:
            break
        _bundle_adjust(model)
    views = model.compute_mean_track_length() if model.num_points3D() else 0.0
    print(f"  tracks completed: {sum(added):,} observations found in the posed photos ({', '.join(f'{n:,}' for n in added)} "
          f"a round), {views:.1f} photos a sparse point")
    return model


def refine_shared_principal_points(model):
    """`model` bundle-adjusted once more with the principal points free, when every camera is
    shared by at least MIN_PHOTOS_PER_PRINCIPAL_POINT posed photos (--camera-mode single or
    per-folder): COLMAP keeps them at the image centre, as one photo cannot tell an offset one
    from a rotation; one lens's many photos can."""
    photos_per_camera = Counter(model.images[image_id].camera_id for image_id in model.reg_image_ids())
    fewest = min(photos_per_camera.values(), default=0)
    if fewest < MIN_PHOTOS_PER_PRINCIPAL_POINT:
        return model
    _bundle_adjust(model, refine_principal_point=True)
    print(f"  principal point refined: {len(photos_per_camera)} camera(s), each shared by {fewest}+ posed photos")
    return model


def _bundle_adjust(model, refine_principal_point: bool = False) -> None:
    """COLMAP's global bundle adjustment of `model` in place, then the points it no longer explains removed."""
    options = pycolmap.BundleAdjustmentOptions()
    options.print_summary = False
    options.refine_principal_point = refine_principal_point
    pycolmap.bundle_adjustment(model, options)
    _filter_points(model)


def report(model, photos: List, photos_folder: Path) -> None:
    """Prints how many photos were posed; a warning names those left out."""
    registered = {model.images[image_id].name for image_id in model.reg_image_ids()}
    left_out = [photo.name for photo in photos if photo.name not in registered]
    if left_out:
        print(f"warning: {len(left_out)} of {len(photos)} photos in {photos_folder} could not be posed and are left out "
              f"of the model: {', '.join(left_out[:10])}{', ...' if len(left_out) > 10 else ''}", file=sys.stderr)
    print(f"posed {len(registered)} of {len(photos)} photos, {model.num_points3D()} sparse points, "
          f"mean reprojection error {model.compute_mean_reprojection_error():.2f} px")


def _options():
    options = pycolmap.IncrementalPipelineOptions()
    options.min_model_size = MIN_REGISTERED_PHOTOS  # small archival sets: keep a model of a few photos
    options.random_seed = RANDOM_SEED
    return options


def drop_disagreeing_photos(model, pairs: List):
    """`model` without the photos its strong verified pairs contradict: first those outside the
    largest group of photos that pairs the model agrees with link (a part joined on wrong pairs,
    such as a wing posed mirrored) and the blocks of that group linked to the rest through one
    photo only, posed onto other photos whose matches do not confirm it (a side of a symmetric
    building posed onto another), then, the worst first, those whose pairs agree less than
    MIN_AGREEMENT; bundle-adjusted again if any was dropped."""
    counts = pair_agreement(model, pairs, min_inliers=1)  # no BA before the drops end: a pair's count stays what it is
    unlinked, misplaced = _unlinked_and_misplaced_photos(model, counts)
    for name in unlinked + misplaced:
        model.deregister_frame(model.find_image_with_name(name).frame_id)
    if unlinked:
        print(f"warning: {len(unlinked)} photo(s) not linked to the others by matches the model agrees with, left out: "
              + ", ".join(unlinked), file=sys.stderr)
    if misplaced:
        print(f"warning: {len(misplaced)} photo(s) posed as a block onto other photos their matches do not confirm, linked "
              "to the rest through one photo (a side of a symmetric building posed onto another), left out: " + ", ".join(misplaced),
              file=sys.stderr)
    dropped: Dict[str, float] = {}
    counts = {names: count for names, count in strong_pairs(counts).items() if not set(names) & set(unlinked + misplaced)}
    while model.num_reg_images() > MIN_REGISTERED_PHOTOS:
        agreement = shares_by_image(counts)
        worst = min(agreement, key=agreement.get, default=None)
        if worst is None or agreement[worst] >= MIN_AGREEMENT:
            break
        dropped[worst] = agreement[worst]
        model.deregister_frame(model.find_image_with_name(worst).frame_id)
        counts = {names: count for names, count in counts.items() if worst not in names}
    if dropped:
        print(f"warning: {len(dropped)} photo(s) posed where their verified matches disagree, left out: "
              + ", ".join(f"{name} ({share:.0%} agree)" for name, share in dropped.items()), file=sys.stderr)
    if unlinked or misplaced or dropped:
        _filter_points(model)  # a point left with two close views would go to infinity in the BA
        _bundle_adjust(model)
    return model


def _unlinked_and_misplaced_photos(model, counts: Dict[Tuple[str, str], Tuple[int, int]]) -> Tuple[List[str], List[str]]:
    """Names of the registered photos outside the largest agreeing group, and of those in blocks of
    it linked to the rest through one photo that the model poses onto other photos without
    matches to confirm it (pair_agreement.py, covisibility.py); none when that group is too
    small to be the model (no strong pairs to judge by). `counts`: pair_agreement's of every
    verified pair."""
    links = agreeing_links(model, counts, MIN_AGREEMENT)
    groups = linked_groups(links)
    if not groups or len(groups[0]) < MIN_REGISTERED_PHOTOS:
        return [], []
    largest = groups[0]
    unlinked = sorted(set(links) - largest)
    blocks = blocks_hanging_on_one_photo({name: links[name] for name in largest})
    if not blocks:
        return unlinked, []
    confirmed, points = confirmed_pairs(counts, MIN_AGREEMENT), observed_points(model)
    misplaced = [block for block in blocks if posed_onto_others(model, block, largest - block, confirmed, points)]
    return unlinked, sorted(set().union(*misplaced))


def _filter_points(model) -> None:
    """Deletes the observations (and points) the mapper itself would: large reprojection error,
    behind a camera, too small a triangulation angle (COLMAP's mapper thresholds)."""
    thresholds = pycolmap.IncrementalMapperOptions()
    pycolmap.ObservationManager(model).filter_all_points3D(thresholds.filter_max_reproj_error, thresholds.filter_min_tri_angle)
