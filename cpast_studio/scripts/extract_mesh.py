"""ns-extract-mesh --load-config RUN/config.yml --output-path mesh.ply --resolution 512 [--frame gt --scene-config config.yaml] [--color-confidence] [--unseen-color field]"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

from cpast_studio.utils.cli import run_command
from cpast_studio.utils.errors import CpastUserError


@dataclass
class ExtractMesh:
    """Extract a colored mesh (marching cubes over the scene sphere) in the COLMAP world frame,
    or with --frame gt in a Heritage-Recon scene's ground-truth frame (config.yaml's sfm2gt)."""

    load_config: Path
    """A run's config.yml."""
    output_path: Path = Path("mesh.ply")
    """Where to write the PLY (vertex colors from the average appearance embedding)."""
    resolution: int = 512
    """Grid cells per axis over the scene cube."""
    block_size: int = 128
    """Cells per block edge; bounds memory at any resolution."""
    device_type: Optional[Literal["cpu", "cuda", "auto"]] = None
    """Device; the run's by default."""
    frame: Literal["colmap", "gt"] = "colmap"
    """colmap: the SfM frame the photos are posed in; gt: mapped by --scene-config's sfm2gt (a LiDAR scan's metric frame)."""
    scene_config: Optional[Path] = None
    """The scene's config.yaml, for --frame gt."""
    unseen_color: Literal["measured", "field"] = "measured"
    """Color where no training color photo sees the surface: measured, the mean hue the color photos show on the seen vertices most like it (in position and slope: walls, roofs, ground), at its own luminance (gray if none is seen); field, the color field's extrapolation (invents hues there: docs/color.md)."""
    color_confidence: bool = False
    """Also mark each vertex seen by a training color photo (PLY property seen_by_color) and write <name>_color_confidence.ply colored by it."""

    def main(self) -> None:
        from cpast_studio.exporter.export_mesh import confidence_mesh_path, export_surface_mesh
        from cpast_studio.utils.eval_utils import eval_setup

        output_from_world = None
        if self.frame == "gt":
            from cpast_studio.evaluation.scene_config import read_scene_config

            if self.scene_config is None:
                raise CpastUserError("--frame gt needs --scene-config (the scene's config.yaml with sfm2gt)")
            output_from_world = read_scene_config(self.scene_config).require("sfm2gt", "by --frame gt")
        _, pipeline, step = eval_setup(self.load_config, device_type=self.device_type)
        path = export_surface_mesh(pipeline, self.output_path, self.resolution, self.block_size, output_from_world,
                                   self.color_confidence, self.unseen_color)
        print(f"Mesh of step {step} written to {path} ({'gt' if output_from_world is not None else 'COLMAP world'} frame)")
        if self.color_confidence:
            confidence = confidence_mesh_path(path)
            print(f"Which vertices a color photo sees (orange) and which only gray photos (blue): {confidence}")


def entrypoint() -> None:
    run_command(ExtractMesh)


if __name__ == "__main__":
    entrypoint()
