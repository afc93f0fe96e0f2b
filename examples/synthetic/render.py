"""Ray-traced radiance of a view, and its development into an 'old photo'.

Radiance: Lambertian albedo lit by a sun (with cast shadows) plus a sky
ambient term; both vary per photo (time of day, weather, era). Rays that
miss every solid see the sky gradient, or a hazy far ground (outside the
plaza, not part of the ground truth) when they point downwards.

Development: panchromatic/orthochromatic grey conversion, exposure, gamma,
contrast, faded blacks, vignetting, blur and grain, optional sepia toning.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from .materials import cell_noise
from .primitives import cast_rays

PANCHROMATIC = np.array([0.30, 0.59, 0.11])
ORTHOCHROMATIC = np.array([0.05, 0.55, 0.40])  # early film: nearly blind to red
SEPIA_HIGHLIGHT = np.array([1.0, 0.88, 0.68])
SEPIA_CURVE = np.array([0.85, 1.0, 1.3])  # per-channel exponents: browner shadows
FAR_GROUND = np.array([0.36, 0.36, 0.27])


@dataclass
class Lighting:
    sun_direction: np.ndarray  # [3] unit vector towards the sun (local frame)
    sun_strength: float
    ambient: float
    overcast: bool

    def to_json(self):
        return {"sun_direction_local": self.sun_direction.round(4).tolist(),
                "sun_strength": round(self.sun_strength, 3), "ambient": round(self.ambient, 3),
                "overcast": self.overcast}


def sample_lighting(rng):
    """Sun mostly from the front half of the building, sometimes overcast."""
    azimuth = np.deg2rad(rng.uniform(-140, 140))
    elevation = np.deg2rad(rng.uniform(18, 62))
    sun = np.array([np.sin(azimuth) * np.cos(elevation), -np.cos(azimuth) * np.cos(elevation), np.sin(elevation)])
    overcast = bool(rng.random() < 0.2)
    if overcast:
        return Lighting(sun, rng.uniform(0.15, 0.3), rng.uniform(0.65, 0.85), True)
    return Lighting(sun, rng.uniform(0.85, 1.15), rng.uniform(0.25, 0.42), False)


@dataclass
class Rendering:
    radiance: np.ndarray  # [H, W, 3] linear RGB
    occluder_coverage: np.ndarray  # [H, W] fraction of the pixel covered by occluders
    signature_coverage: np.ndarray  # [H, W] fraction of the pixel showing the signature part


MAX_RAYS_PER_CHUNK = 1 << 20
"""Rays cast at once: a 1600 px photo is cast in a few chunks (about 1 GB each), the demo's in one."""


def render_view(view, solids, occluders, lighting, signature_part, supersample=2):
    """Radiance and coverage maps of one view; occluders are rendered for this view only."""
    scene = list(solids) + list(occluders)
    origins, dirs = view.pixel_rays(supersample)  # [H * W * s * s, 3] each
    rays_per_row = view.width * supersample * supersample
    rows_per_chunk = max(1, MAX_RAYS_PER_CHUNK // rays_per_row)
    chunks = [_cast_and_shade(scene, origins[start:stop], dirs[start:stop], lighting)
              for start, stop in _row_chunks(view.height, rows_per_chunk, rays_per_row)]
    radiance = np.concatenate([chunk[0] for chunk in chunks])  # [num_rays, 3]
    solid_index = np.concatenate([chunk[1] for chunk in chunks])  # [num_rays]
    is_occluder = np.zeros(len(scene) + 1, dtype=bool)
    is_occluder[len(solids):-1] = True  # index -1 (a miss) maps to the last, False entry
    is_signature = np.array([s.part == signature_part for s in scene] + [False])

    def per_pixel(values):
        return values.reshape(view.height, view.width, supersample * supersample, -1).mean(axis=2)

    return Rendering(
        radiance=per_pixel(radiance),
        occluder_coverage=per_pixel(is_occluder[solid_index].astype(float))[..., 0],
        signature_coverage=per_pixel(is_signature[solid_index].astype(float))[..., 0],
    )


def _row_chunks(height, rows_per_chunk, rays_per_row):
    """(start, stop) ray ranges of whole pixel rows."""
    return [(row * rays_per_row, min(row + rows_per_chunk, height) * rays_per_row)
            for row in range(0, height, rows_per_chunk)]


def _cast_and_shade(scene, origins, dirs, lighting):
    """Radiance [num_rays, 3] and hit solid index [num_rays] (-1: sky or far ground)."""
    t, solid_index, normals = cast_rays(scene, origins, dirs)
    radiance = background_radiance(origins, dirs, lighting)  # [num_rays, 3]
    hit = solid_index >= 0
    points = origins[hit] + t[hit, None] * dirs[hit]
    albedo = _albedo(scene, solid_index[hit], points, normals[hit])
    radiance[hit] = _shade(scene, points, normals[hit], albedo, lighting)
    return radiance, solid_index


def _albedo(scene, solid_index, points, normals):
    albedo = np.zeros_like(points)  # [num_hits, 3]
    for index in np.unique(solid_index):
        rows = solid_index == index
        albedo[rows] = scene[index].material.albedo(points[rows], normals[rows])
    return albedo


def _shade(scene, points, normals, albedo, lighting):
    """Lambert: albedo * (sky ambient + sun * cos * unshadowed); [num_hits, 3]."""
    cos_sun = normals @ lighting.sun_direction
    lit_side = np.flatnonzero(cos_sun > 0)
    unshadowed = np.zeros(len(points))
    if len(lit_side):
        starts = points[lit_side] + 0.01 * normals[lit_side]
        toward_sun = np.broadcast_to(lighting.sun_direction, starts.shape).copy()
        blocker_t, _, _ = cast_rays(scene, starts, toward_sun)
        unshadowed[lit_side] = np.isinf(blocker_t)
    sky_visibility = 0.75 + 0.25 * normals[:, 2]  # more sky light on upward-facing surfaces
    irradiance = lighting.ambient * sky_visibility + lighting.sun_strength * np.maximum(cos_sun, 0) * unshadowed
    return albedo * irradiance[:, None]


def background_radiance(origins, dirs, lighting):
    """Sky gradient, or hazy far ground for downward rays; [num_rays, 3]."""
    up = np.clip(dirs[:, 2], 0, 1)[:, None]
    horizon, zenith = np.array([0.86, 0.88, 0.90]), np.array([0.45, 0.58, 0.85])
    if lighting.overcast:
        zenith = np.array([0.75, 0.77, 0.80])
    brightness = 0.6 + 0.5 * lighting.ambient + 0.3 * lighting.sun_strength
    radiance = (horizon + (zenith - horizon) * np.sqrt(up)) * brightness
    down = dirs[:, 2] < -1e-4
    t = -origins[down, 2] / dirs[down, 2]
    ground = origins[down, :2] + t[:, None] * dirs[down, :2]
    patchiness = 1 + 0.35 * (cell_noise(np.floor(ground / 4.0)) - 0.5)
    lit = lighting.ambient + lighting.sun_strength * max(lighting.sun_direction[2], 0)
    haze = (1 - np.exp(-t / 250.0))[:, None]
    radiance[down] = (1 - haze) * FAR_GROUND * (patchiness * lit)[:, None] + haze * horizon
    return radiance


# ---------------------------------------------------------------- developing


@dataclass
class PhotoStyle:
    mode: str  # "color", "gray" (1 channel), "gray_rgb" (3 equal channels) or "sepia"
    file_format: str  # "jpg" or "png"
    exposure: float
    gamma: float
    contrast: float
    black_level: float
    vignette: float
    blur_sigma: float
    grain: float
    film_red_sensitivity: float  # 1: panchromatic grey conversion, 0: orthochromatic
    jpeg_quality: int

    def falloff(self, height, width):
        """Multiplicative exposure falloff [H, W] of the print: the lens's vignetting."""
        return _vignette(height, width, self.vignette)

    def grain_noise(self, rng, shape):
        """Additive film grain of the given shape: independent per pixel."""
        return rng.normal(0, self.grain, shape)

    @property
    def gray_weights(self):
        return self.film_red_sensitivity * PANCHROMATIC + (1 - self.film_red_sensitivity) * ORTHOCHROMATIC

    def to_json(self):
        out = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in self.__dict__.items()}
        if self.mode != "color":
            out["gray_weights"] = self.gray_weights.round(4).tolist()
        return out


def sample_style(rng, mode):
    """Random developing parameters; monochrome photos are older: blurrier, grainier, more vignetting."""
    old = mode != "color"
    return PhotoStyle(
        mode=mode,
        file_format="jpg" if (mode == "color" or rng.random() < 0.55) else "png",
        exposure=float(np.exp(rng.uniform(np.log(0.55), np.log(1.1)))),
        gamma=rng.uniform(1.8, 2.6),
        contrast=rng.uniform(0.8, 1.35) if old else rng.uniform(0.95, 1.15),
        black_level=rng.uniform(0.0, 0.12) if old else rng.uniform(0, 0.03),
        vignette=rng.uniform(0.1, 0.45) if old else rng.uniform(0, 0.15),
        blur_sigma=rng.uniform(0.3, 0.9) if old else rng.uniform(0.0, 0.4),
        grain=rng.uniform(0.01, 0.03) if old else rng.uniform(0.003, 0.01),
        film_red_sensitivity=rng.uniform(0, 1),
        jpeg_quality=int(rng.integers(78, 94)),
    )


def develop(radiance, style, rng):
    """uint8 photo: [H, W] for mode "gray", else [H, W, 3] RGB."""
    image = radiance if style.mode == "color" else radiance @ style.gray_weights[:, None]  # [H, W, C]
    image = np.clip(image * style.exposure, 0, 1) ** (1 / style.gamma)
    image = np.clip(0.5 + (image - 0.5) * style.contrast, 0, 1)
    image = style.black_level + (1 - style.black_level) * image
    image = image * style.falloff(*image.shape[:2])[..., None]
    if style.blur_sigma > 0.05:
        image = cv2.GaussianBlur(image, (0, 0), style.blur_sigma).reshape(image.shape)
    image = image + style.grain_noise(rng, image.shape[:2] + (1,) if style.mode != "color" else image.shape)
    image = np.clip(image, 0, 1)
    if style.mode == "sepia":
        image = SEPIA_HIGHLIGHT * image ** SEPIA_CURVE  # [H, W, 3]
    elif style.mode == "gray_rgb":
        image = np.repeat(image, 3, axis=2)
    elif style.mode == "gray":
        image = image[..., 0]
    return np.round(image * 255).astype(np.uint8)


def _vignette(height, width, strength):
    """Multiplicative falloff [H, W]: 1 at the centre, 1 - strength in the corners."""
    y, x = np.mgrid[0:height, 0:width]
    r2 = ((x + 0.5) / width - 0.5) ** 2 + ((y + 0.5) / height - 0.5) ** 2
    return 1 - strength * r2 / 0.5
