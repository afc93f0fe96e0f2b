"""ns-viewer --load-config RUN/config.yml: a finished run in the live web viewer (the page that
ns-train --vis viewer serves, without the training controls). Ctrl-C stops it."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

from cpast_studio.configs.base_config import ViewerConfig
from cpast_studio.utils.cli import run_command


@dataclass
class ViewRun:
    """Open a trained run in the web viewer."""

    load_config: Path
    """A run's config.yml."""
    viewer: ViewerConfig = field(default_factory=ViewerConfig)
    """Web viewer settings (port, host, resolutions)."""
    load_step: Optional[int] = None
    """Checkpoint step to show; the latest when not given."""
    device_type: Optional[Literal["cpu", "cuda", "auto"]] = None
    """Device; the run's by default."""

    def main(self) -> None:
        from cpast_studio.utils.eval_utils import eval_setup
        from cpast_studio.viewer.viewer import Viewer

        _, pipeline, step = eval_setup(self.load_config, self.load_step, device_type=self.device_type)
        viewer = Viewer(self.viewer, pipeline, checkpoint_step=step)
        print(f"Viewer at {viewer.url} (Ctrl-C stops it)", flush=True)
        try:
            while True:
                time.sleep(1.0)
        finally:
            viewer.stop()


def entrypoint() -> None:
    run_command(ViewRun)


if __name__ == "__main__":
    entrypoint()
