"""The synthetic buildings, assembled from analytic primitives.

Local frame: metres, z up, ground (top of the plaza slab) at z = 0, main
facade facing -y, building centred on x = 0.
"""

from dataclasses import dataclass

import numpy as np

from .materials import Material
from .primitives import box, cylinder, gable_prism, half_cylinder, polyhedron, pyramid, sphere_cap

SANDSTONE = (0.80, 0.70, 0.54)
LIGHT_STONE = (0.88, 0.82, 0.70)
WARM_BEIGE = (0.84, 0.74, 0.60)
PAVING = (0.56, 0.53, 0.48)
TERRACOTTA_RED = (0.78, 0.16, 0.10)
COPPER_GREEN = (0.28, 0.62, 0.50)
SLATE = (0.30, 0.31, 0.35)
DARK_METAL = (0.22, 0.20, 0.19)
COBALT_BLUE = (0.16, 0.26, 0.62)


@dataclass
class Building:
    """Ground-truth solids (building parts + plaza) and what the cameras should look at."""

    name: str
    solids: list
    signature_part: str  # the strongly coloured part, e.g. "dome"
    signature_description: str
    look_at: np.ndarray  # [3] centre of the full views
    detail_box: tuple  # (lo [3], hi [3]) region the close-up views aim at
    bounding_radius: float  # radius around look_at enclosing the building

    @property
    def building_solids(self):
        return [s for s in self.solids if s.part != "plaza"]

    def horizontal_bbox(self):
        """(lo_xy [2], hi_xy [2]) of the building without the plaza."""
        points = np.concatenate([s.hull_points for s in self.building_solids])
        return points[:, :2].min(axis=0), points[:, :2].max(axis=0)


def _plaza(x_half, y0, y1):
    material = Material(PAVING, "paving", {"slab": 1.5, "contrast": 0.25})
    return box((-x_half, y0, -0.4), (x_half, y1, 0.0), material=material, part="plaza")


def _stone(base=SANDSTONE, windows=None, contrast=0.16):
    return Material(base, "ashlar", {"course": 0.6, "block": 1.3, "contrast": contrast}, windows=windows)


def _stepped_plinth(x_half, y_front, y_back, step_height, num_steps, inset):
    """Steps rising towards the building: each one narrower and set back by `inset`."""
    return [
        box(
            (-(x_half - k * inset), y_front + k * inset, k * step_height),
            (x_half - k * inset, y_back, (k + 1) * step_height),
            material=_stone(LIGHT_STONE),
            part="plinth",
        )
        for k in range(num_steps)
    ]


def _row_of_posts(start, stop, count, radius, z0, z1, part="balustrade"):
    """Thin cylinders evenly spaced from start [2] to stop [2]."""
    material = Material(LIGHT_STONE)
    return [
        cylinder(xy, radius, z0, z1, sections=8, material=material, part=part)
        for xy in np.linspace(start, stop, count)
    ]


def _portico(column_xs, column_y, floor_z, capital_z, radius=0.7):
    """Columns on square bases under square capitals, then the entablature and the pediment."""
    stone, shaft = _stone(LIGHT_STONE), Material(LIGHT_STONE)
    half = radius + 0.25
    solids = []
    for x in column_xs:
        solids.append(box((x - half, column_y - half, floor_z), (x + half, column_y + half, floor_z + 0.5),
                          material=stone, part="column_base"))
        solids.append(cylinder((x, column_y), radius, floor_z + 0.5, capital_z, sections=24, material=shaft,
                               part="column"))
        solids.append(box((x - half, column_y - half, capital_z), (x + half, column_y + half, capital_z + 0.4),
                          material=stone, part="capital"))
    solids.append(box((-12, -8.8, 11.0), (12, 0.5, 12.6), material=_stone(WARM_BEIGE), part="entablature"))
    solids.append(gable_prism(-12.4, 12.4, -9.0, 1.0, 12.6, 16.2, ridge_along="y",
                              material=_stone(WARM_BEIGE), part="pediment"))
    return solids


def _roof_balustrades(x_edge, z0, z1):
    """Thin posts and a rail along both side edges of the flat roof, and short rows beside the pediment."""
    solids = []
    for side in (-1, 1):
        x = side * x_edge
        solids += _row_of_posts((x, 1.0), (x, 21.8), 15, 0.11, z0, z1)
        solids += _row_of_posts((side * 12.9, -0.3), (x, -0.3), 3, 0.11, z0, z1)
        rail = box((x - 0.15, 0.9, z1), (x + 0.15, 21.9, z1 + 0.2), material=Material(LIGHT_STONE), part="balustrade")
        solids.append(rail)
    return solids


def _dome(center_xy, z_drum, z_springing, radius):
    """Windowed drum, cornice ring, ribbed red hemisphere, lantern and a thin flagpole."""
    drum_windows = {"bay": 2.4, "floor": 4.2, "z0": z_drum, "floors": 1}
    lantern_z = z_springing + radius - 0.3
    return [
        cylinder(center_xy, radius - 0.2, z_drum, z_springing - 0.5, material=_stone(WARM_BEIGE, windows=drum_windows),
                 part="drum"),
        cylinder(center_xy, radius + 0.25, z_springing - 0.5, z_springing, material=_stone(LIGHT_STONE),
                 part="drum_cornice"),
        sphere_cap((*center_xy, z_springing), radius, z_springing, part="dome",
                   material=Material(TERRACOTTA_RED, "ribs", {"center": (*center_xy, z_springing), "num_ribs": 16})),
        cylinder(center_xy, 1.0, lantern_z, lantern_z + 2.0, sections=16, material=_stone(LIGHT_STONE), part="lantern"),
        pyramid((*center_xy, lantern_z + 2.0), 1.25, 1.2, 8, material=Material(DARK_METAL), part="lantern_roof"),
        cylinder(center_xy, 0.09, lantern_z + 3.0, lantern_z + 8.1, sections=8, material=Material(DARK_METAL),
                 part="flagpole"),
    ]


def theater():
    """Domed theatre: portico of 6 columns on a stepped plinth, pediment, red dome with a flagpole."""
    facade_windows = {"bay": 3.0, "floor": 4.2, "z0": 1.6, "floors": 3}
    solids = [_plaza(45.0, -52.0, 42.0)]
    solids += _stepped_plinth(13.2, -10.4, 0.5, 0.4, 3, 0.45)
    solids.append(box((-15, 0, 0), (15, 22, 14), material=_stone(windows=facade_windows), part="body"))
    solids.append(box((-15.6, -0.6, 14), (15.6, 22.6, 14.8), material=_stone(LIGHT_STONE), part="cornice"))
    solids += _portico(np.linspace(-10, 10, 6), column_y=-7.4, floor_z=1.2, capital_z=10.6)
    solids += _roof_balustrades(14.9, 14.8, 15.8)
    solids += _dome((0.0, 11.0), z_drum=14.8, z_springing=19.5, radius=6.2)
    return Building(
        name="theater",
        solids=solids,
        signature_part="dome",
        signature_description="saturated red terracotta dome",
        look_at=np.array([0.0, 6.0, 12.0]),
        detail_box=(np.array([-12.0, -8.0, 2.0]), np.array([12.0, 0.0, 12.0])),
        bounding_radius=27.0,
    )


def _buttresses(x_wall, ys, depth, width, height):
    """Thin slabs standing against both long walls of the nave at the given y positions."""
    solids = []
    for side in (-1, 1):
        inner, outer = side * x_wall, side * (x_wall + depth)
        for y in ys:
            lo, hi = (min(inner, outer), y - width / 2, 0), (max(inner, outer), y + width / 2, height)
            solids.append(box(lo, hi, material=_stone(SANDSTONE), part="buttress"))
    return solids


def _apse(center_xy, radius, height, roof_height):
    """Half-cylinder closing the nave's back, with a half-cone slate roof."""
    angles = np.linspace(0, np.pi, 13)
    eaves = np.stack([center_xy[0] + (radius + 0.4) * np.cos(angles), center_xy[1] + (radius + 0.4) * np.sin(angles),
                      np.full(len(angles), height)], axis=1)
    roof = np.vstack([eaves, [center_xy[0], center_xy[1], height + roof_height]])
    return [half_cylinder(center_xy, radius, 0.0, height, (0, 1), material=_stone(WARM_BEIGE), part="apse"),
            polyhedron(roof, material=Material(SLATE, "slate"), part="apse_roof")]


def _bell_tower(x_half, y0, y1, height, spire_height):
    """Tall square tower with belfry openings, cornice, green copper spire and a thin cross."""
    windows = {"bay": 3.0, "floor": 4.0, "z0": height - 5.5, "floors": 1, "width": 0.2, "height": 0.35}
    yc = (y0 + y1) / 2
    top = height + 0.6 + spire_height
    metal = Material(DARK_METAL)
    return [
        box((-x_half, y0, 0), (x_half, y1, height), material=_stone(SANDSTONE, windows=windows), part="tower"),
        box((-x_half - 0.35, y0 - 0.35, height), (x_half + 0.35, y1 + 0.35, height + 0.6),
            material=_stone(LIGHT_STONE), part="tower_cornice"),
        pyramid((0, yc, height + 0.6), x_half + 0.4, spire_height, 8, rotation=np.pi / 8, part="spire",
                material=Material(COPPER_GREEN, "slate", {"contrast": 0.12})),
        cylinder((0, yc), 0.08, top - 0.6, top + 2.4, sections=8, material=metal, part="cross"),
        box((-0.7, yc - 0.08, top + 1.1), (0.7, yc + 0.08, top + 1.26), material=metal, part="cross"),
    ]


def chapel():
    """Chapel: nave with a gabled slate roof, apse, tall bell tower with a green copper spire."""
    nave_windows = {"bay": 3.2, "floor": 7.0, "z0": 1.5, "floors": 1, "width": 0.15, "height": 0.32}
    solids = [_plaza(32.0, -40.0, 44.0)]
    solids.append(box((-6.5, -0.5, 0), (6.5, 26.5, 0.6), material=_stone(LIGHT_STONE), part="plinth"))
    solids.append(box((-6, 0, 0.6), (6, 26, 10), material=_stone(WARM_BEIGE, windows=nave_windows), part="nave"))
    solids.append(gable_prism(-6.6, 6.6, -0.3, 26.0, 10, 15.5, ridge_along="y", material=Material(SLATE, "slate"),
                              part="roof"))
    solids += _apse((0.0, 26.0), 5.2, 8.5, 3.5)
    solids += _buttresses(6.0, np.linspace(3, 23, 5), depth=1.0, width=0.6, height=7.5)
    solids += _bell_tower(3.0, -6.5, 0.0, 24.0, 12.0)
    return Building(
        name="chapel",
        solids=solids,
        signature_part="spire",
        signature_description="green copper spire",
        look_at=np.array([0.0, 9.0, 12.0]),
        detail_box=(np.array([-6.0, -6.5, 1.5]), np.array([6.0, 0.0, 10.0])),
        bounding_radius=30.0,
    )


def _clock(center_xz, y_face, radius):
    """Octagonal clock face standing 0.2 m proud of a wall that faces -y at y_face."""
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False) + np.pi / 8
    rim = np.stack([center_xz[0] + radius * np.cos(angles), center_xz[1] + radius * np.sin(angles)], axis=1)
    vertices = [(x, y, z) for x, z in rim for y in (y_face - 0.2, y_face)]
    return polyhedron(vertices, material=Material(LIGHT_STONE), part="clock")


def _hipped_roof(x_half, y0, y1, z_eaves, z_ridge, ridge_half):
    """Four-sided roof over [-x_half, x_half] x [y0, y1], its ridge along x."""
    ym = (y0 + y1) / 2
    eaves = [(x, y, z_eaves) for x in (-x_half, x_half) for y in (y0, y1)]
    return polyhedron(eaves + [(-ridge_half, ym, z_ridge), (ridge_half, ym, z_ridge)],
                      material=Material(SLATE, "slate"), part="roof")


def town_hall():
    """Town hall: a long two-storey block under a hipped slate roof, two end pavilions with gables,
    and a clock tower over the entrance under a blue pyramid roof."""
    windows = {"bay": 3.4, "floor": 4.5, "z0": 1.2, "floors": 2}
    pavilion_windows = {"bay": 3.0, "floor": 4.5, "z0": 1.2, "floors": 2, "width": 0.2}
    tower_windows = {"bay": 7.0, "floor": 4.0, "z0": 9.5, "floors": 2, "width": 0.12, "height": 0.3}
    solids = [_plaza(42.0, -44.0, 38.0)]
    solids.append(box((-22.5, -2.6, 0), (22.5, 16.6, 0.6), material=_stone(LIGHT_STONE), part="plinth"))
    solids.append(box((-16, 0, 0.6), (16, 14, 10), material=_stone(WARM_BEIGE, windows=windows), part="body"))
    solids.append(_hipped_roof(16.3, -0.3, 14.3, 10, 14.5, 10.0))
    for side in (-1, 1):
        x0, x1 = sorted((side * 16.0, side * 22.0))
        solids.append(box((x0, -2, 0.6), (x1, 16, 12), material=_stone(SANDSTONE, windows=pavilion_windows),
                          part="pavilion"))
        solids.append(gable_prism(x0 - 0.3, x1 + 0.3, -2.3, 16.3, 12, 16.5, ridge_along="y",
                                  material=Material(SLATE, "slate"), part="pavilion_roof"))
    solids.append(box((-3.5, -3.5, 0.6), (3.5, 3.5, 24), material=_stone(SANDSTONE, windows=tower_windows),
                      part="tower"))
    solids.append(box((-3.9, -3.9, 24), (3.9, 3.9, 24.6), material=_stone(LIGHT_STONE), part="tower_cornice"))
    solids.append(_clock((0.0, 19.5), -3.5, 1.6))
    solids.append(pyramid((0, 0, 24.6), 3.9 * np.sqrt(2), 7.5, 4, rotation=np.pi / 4, part="tower_roof",
                          material=Material(COBALT_BLUE, "slate", {"contrast": 0.12})))
    solids.append(cylinder((0, 0), 0.08, 31.0, 34.5, sections=8, material=Material(DARK_METAL), part="flagpole"))
    solids += _stepped_plinth(5.5, -7.0, -2.6, 0.2, 3, 0.5)
    return Building(
        name="town_hall",
        solids=solids,
        signature_part="tower_roof",
        signature_description="cobalt blue slate roof of the clock tower",
        look_at=np.array([0.0, 6.0, 11.0]),
        detail_box=(np.array([-16.0, -4.0, 1.5]), np.array([16.0, 0.0, 10.0])),
        bounding_radius=29.0,
    )


BUILDINGS = {"theater": theater, "chapel": chapel, "town_hall": town_hall}
