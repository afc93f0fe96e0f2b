"""ns-extract-mesh --load-config RUN/config.yml --output-path mesh.ply --resolution 512"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

from cpast_studio.utils.cli import run_command


@dataclass
class ExtractMesh:
    """Extract a colored mesh (marching cubes over the scene sphere) in the COLMAP world frame."""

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

    def main(self) -> None:
        from cpast_studio.exporter.export_mesh import export_surface_mesh
        from cpast_studio.utils.eval_utils import eval_setup

        _, pipeline, step = eval_setup(self.load_config, device_type=self.device_type)
        path = export_surface_mesh(pipeline, self.output_path, self.resolution, self.block_size)
        print(f"Mesh of step {step} written to {path}")


def entrypoint() -> None:
    run_command(ExtractMesh)


if __name__ == "__main__":
    entrypoint()
