"""The GUI panel: progress, pause / resume, render settings and the mesh button."""

from __future__ import annotations

from typing import Callable, Sequence

from cpast_studio.viewer.pictures import RENDER_MODES
from cpast_studio.viewer.render_thread import RenderSettings

AVERAGE_APPEARANCE = "average"
PAUSE_LABEL, RESUME_LABEL = "Pause training", "Resume training"
MIN_RESOLUTION, MAX_RESOLUTION, RESOLUTION_STEP = 32, 1024, 32
MIN_MESH_RESOLUTION, MAX_MESH_RESOLUTION, DEFAULT_MESH_RESOLUTION = 32, 512, 128


def appearance_options(photo_names: Sequence[str]) -> tuple:
    return (AVERAGE_APPEARANCE, *photo_names)


def appearance_index(choice: str, photo_names: Sequence[str]):
    """None for the average appearance, else the index of the chosen training photo."""
    return None if choice == AVERAGE_APPEARANCE else list(photo_names).index(choice)


class Panel:
    """The widgets; the viewer attaches the callbacks."""

    def __init__(self, gui, photo_names: Sequence[str], still_resolution: int, training: bool) -> None:
        self.photo_names = list(photo_names)
        self.status = gui.add_markdown("Starting ...")
        self.pause_button = gui.add_button(PAUSE_LABEL, icon="player-pause") if training else None
        with gui.add_folder("Render"):
            self.mode = gui.add_dropdown("Mode", tuple(RENDER_MODES), initial_value="RGB")
            self.appearance = gui.add_dropdown(
                "Appearance", appearance_options(self.photo_names), initial_value=AVERAGE_APPEARANCE,
                hint="the average appearance embedding, or a training photo's",
            )
            self.resolution = gui.add_slider(
                "Resolution", MIN_RESOLUTION, MAX_RESOLUTION, RESOLUTION_STEP,
                min(MAX_RESOLUTION, max(MIN_RESOLUTION, still_resolution)), hint="longest side, pixels, once the camera stops",
            )
            self.render_info = gui.add_markdown("")
        with gui.add_folder("Mesh"):
            self.mesh_resolution = gui.add_slider(
                "Mesh resolution", MIN_MESH_RESOLUTION, MAX_MESH_RESOLUTION, MIN_MESH_RESOLUTION, DEFAULT_MESH_RESOLUTION,
                hint="marching-cubes cells per side of the scene box",
            )
            self.mesh_button = gui.add_button("Extract mesh", icon="cube")
            self.mesh_info = gui.add_markdown("")

    def settings(self) -> RenderSettings:
        return RenderSettings(
            self.mode.value, appearance_index(self.appearance.value, self.photo_names), int(self.resolution.value)
        )

    def on_settings_changed(self, callback: Callable[[], None]) -> None:
        for widget in (self.mode, self.appearance, self.resolution):
            widget.on_update(lambda event: callback())

    def show_paused(self, paused: bool) -> None:
        self.pause_button.label = RESUME_LABEL if paused else PAUSE_LABEL
        self.pause_button.icon = "player-play" if paused else "player-pause"
