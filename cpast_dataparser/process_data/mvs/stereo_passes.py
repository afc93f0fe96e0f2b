"""The per-photo passes of dense stereo over an undistorted workspace: which photos each photo
is matched against (written to stereo/patch-match.cfg), then PatchMatch photo by photo with a
small cache of photos, so that memory holds one photo and its sources."""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
from typing import List, Tuple

import numpy as np
import torch

from cpast_dataparser.process_data.mvs import colmap_arrays, neighbours, previews
from cpast_dataparser.process_data.mvs.consistency_filter import FilterOptions, filter_depth_map
from cpast_dataparser.process_data.mvs.patch_match import DepthNormalMap, PatchMatch, PatchMatchOptions
from cpast_dataparser.process_data.mvs.photo_consistency import CostOptions, PhotoConsistency
from cpast_dataparser.process_data.mvs.plane_support_filter import keep_supported_depths
from cpast_dataparser.process_data.mvs.sparse_prior import planes_from_points
from cpast_dataparser.process_data.mvs.views import StereoView, ViewImage, half_size, load_view_image, read_views
from cpast_studio.utils.pycolmap_import import pycolmap


class StereoPasses:
    """The photos of `dense/sparse`, their sources and depth ranges, and the passes over them."""

    def __init__(self, dense: Path, config, device: torch.device):
        self.dense, self.config, self.device = dense, config, device
        reconstruction = pycolmap.Reconstruction(str(dense / "sparse"))
        self.views: List[StereoView] = read_views(reconstruction)
        self.tracks = tracks = neighbours.read_tracks(reconstruction, sorted(reconstruction.reg_image_ids()))
        self.sources = neighbours.source_views(tracks, np.stack([view.center for view in self.views]),
                                               config.max_source_images, config.min_triangulation_angle)
        self.depth_ranges: List[Tuple[float, float]] = neighbours.depth_ranges(tracks, np.stack([view.cam_from_world for view in self.views]))
        self._images: "OrderedDict[int, ViewImage]" = OrderedDict()
        self._write_sources()

    def photometric(self, index: int) -> None:
        """PatchMatch coarse to fine (from random and sparse-point planes at the coarsest level,
        then from the level below); writes the photo's .photometric maps."""
        if not self._can_match(index):
            self._write_maps(index, "photometric", self._empty(index))
            return
        config = self.config
        levels = [[self._image(index)] + [self._image(source) for source in self.sources[index]]]
        for _ in range(config.num_levels - 1):
            levels.insert(0, [half_size(image) for image in levels[0]])
        maps = None
        for level, images in enumerate(levels):
            consistency = PhotoConsistency(images[0], images[1:], self._cost_options())
            start = maps if maps is not None else planes_from_points(images[0].view, self._observed_points(index), self.device)
            iterations = config.num_iterations if level == 0 else config.fine_iterations
            maps = self._patch_match(index, consistency, images[0].valid, iterations).run(start)
        self._write_maps(index, "photometric", maps)

    def geometric(self, index: int) -> None:
        """PatchMatch from the photometric maps with the sources' maps in the cost, then COLMAP's
        filter and the plane-support filter; writes the photo's .geometric maps and its preview."""
        if not self._can_match(index):
            self._write_maps(index, "geometric", self._empty(index))
            return
        config = self.config
        sources = self.sources[index]
        source_depths = [torch.as_tensor(self._read_map(source, "depth", "photometric"), device=self.device) for source in sources]
        consistency = PhotoConsistency(self._image(index), [self._image(source) for source in sources], self._cost_options(), source_depths)
        maps = self._read_maps(index, "photometric")
        if config.geometric_iterations > 0:
            maps = self._patch_match(index, consistency, self._image(index).valid, config.geometric_iterations).run(maps)
        maps = filter_depth_map(maps, consistency, FilterOptions(config.filter_min_ncc, config.filter_min_triangulation_angle,
                                                                 config.filter_min_num_consistent, config.filter_max_reprojection_error))
        rays = consistency.rays(torch.arange(maps.depth.numel(), device=self.device)).view(*maps.depth.shape, 3)  # [H, W, 3]
        maps = keep_supported_depths(maps, rays, config.filter_min_plane_support)
        self._write_maps(index, "geometric", maps)
        previews.write_preview(self.dense / "stereo" / "previews" / f"{self.views[index].name}.png",
                               self._image(index).gray.cpu().numpy(), maps.depth.cpu().numpy(), maps.normal.cpu().numpy())

    def _can_match(self, index: int) -> bool:
        low, high = self.depth_ranges[index]
        return len(self.sources[index]) > 0 and 0 < low < high

    def _patch_match(self, index: int, consistency: PhotoConsistency, valid: torch.Tensor, num_iterations: int) -> PatchMatch:
        config = self.config
        options = PatchMatchOptions(num_iterations, config.far_distance, config.depth_perturbation, config.normal_perturbation)
        generator = torch.Generator(device=self.device).manual_seed(config.seed * 100_003 + index)
        return PatchMatch(consistency, self.depth_ranges[index], valid, options, generator)

    def _observed_points(self, index: int) -> np.ndarray:  # [n, 3]
        return self.tracks.positions[self.tracks.observation_points[self.tracks.observation_views == index]]

    def _cost_options(self) -> CostOptions:
        config = self.config
        return CostOptions(config.window_radius, config.window_step, config.sigma_color, config.num_best_views,
                           config.geometric_weight, config.geometric_max_error)

    def _image(self, index: int) -> ViewImage:
        """The photo, from a cache of the last few (a photo and its sources)."""
        if index in self._images:
            self._images.move_to_end(index)
            return self._images[index]
        image = load_view_image(self.views[index], self.dense, self.device)
        self._images[index] = image
        while len(self._images) > 2 * (self.config.max_source_images + 1):
            self._images.popitem(last=False)
        return image

    def _empty(self, index: int) -> DepthNormalMap:
        view = self.views[index]
        return DepthNormalMap(torch.zeros(view.height, view.width), torch.zeros(view.height, view.width, 3),
                              torch.full((view.height, view.width), float("inf")))

    def _map_path(self, index: int, what: str, kind: str) -> Path:
        return self.dense / "stereo" / f"{what}_maps" / f"{self.views[index].name}.{kind}.bin"

    def _write_maps(self, index: int, kind: str, maps: DepthNormalMap) -> None:
        colmap_arrays.write_array(self._map_path(index, "depth", kind), maps.depth.cpu().numpy())
        colmap_arrays.write_array(self._map_path(index, "normal", kind), maps.normal.cpu().numpy())

    def _read_map(self, index: int, what: str, kind: str) -> np.ndarray:
        return colmap_arrays.read_array(self._map_path(index, what, kind))

    def _read_maps(self, index: int, kind: str) -> DepthNormalMap:
        depth = torch.as_tensor(self._read_map(index, "depth", kind), device=self.device)
        normal = torch.as_tensor(self._read_map(index, "normal", kind), device=self.device)
        return DepthNormalMap(depth, normal, torch.full_like(depth, float("inf")))

    def _write_sources(self) -> None:
        """stereo/patch-match.cfg as COLMAP writes it: each photo's name, then its sources' names."""
        lines = []
        for view, sources in zip(self.views, self.sources):
            lines += [view.name, ", ".join(self.views[source].name for source in sources)]
        (self.dense / "stereo" / "patch-match.cfg").write_text("\n".join(lines) + "\n", encoding="utf-8")
