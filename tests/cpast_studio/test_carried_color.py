"""Color where no color photo sees the surface: the mean hue measured on the seen vertices most
like it (in position and slope), at the vertex's own luminance; gray where none is seen."""

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from cpast_studio.exporter.carried_color import (NUM_NEIGHBOURS, REPRESENTATIVE_CELL, cameras_up, carry_color_to_unseen, neighbour_averaging,
                                                 one_per_cell, search_space, surface_slopes)
from cpast_studio.exporter.marching_cubes import extract_mesh
from cpast_studio.utils.colors import LUMINANCE_WEIGHTS

RED, BLUE = np.array([0.8, 0.2, 0.1]), np.array([0.1, 0.2, 0.7])
ROOF_PITCH = np.radians(40.0)


def chromaticity(colors: np.ndarray) -> np.ndarray:
    return colors / colors.sum(axis=1, keepdims=True)


def at_luminance(hue: np.ndarray, luminance: float) -> np.ndarray:
    return hue / (hue @ LUMINANCE_WEIGHTS) * luminance


def two_materials(count=2000, seed=0):
    """Vertices of two materials side by side (x below or above 1) on a plane, [v, 3]; [v] material."""
    rng = np.random.default_rng(seed)
    material = rng.integers(0, 2, count)
    positions = np.c_[material + rng.random(count), rng.random(count), np.zeros(count)]
    return positions, material, rng


def wall_under_a_roof(count=40_000, seed=0):
    """A wall (z in [0, 1], slope 0) and the roof on it (z in [1, 1.5], slope cos 40 degrees), 4 long
    (x), seen by the color photos on the left half only; [v, 3] positions, [v] slopes, [v] material
    (0 wall, 1 roof), [v] seen."""
    rng = np.random.default_rng(seed)
    material = (rng.random(count) < 0.4).astype(int)
    x = rng.uniform(0, 4, count)
    height = np.where(material == 0, rng.uniform(0, 1, count), 1 + rng.uniform(0, 0.5, count))
    depth = np.where(material == 0, 0.0, (height - 1) / np.tan(ROOF_PITCH))  # the roof leans back from the eave
    slopes = np.where(material == 0, 0.0, np.cos(ROOF_PITCH)) + rng.normal(0, 0.05, count)
    return np.c_[x, depth, height], np.abs(slopes), material, x < 2


def test_each_unseen_vertex_takes_the_hue_measured_on_its_material_at_its_own_luminance():
    positions, slopes, material, seen = wall_under_a_roof()
    rng = np.random.default_rng(1)
    field = rng.uniform(0.05, 0.3, (len(material), 3))  # invented hues, dark enough for red to fit
    field[seen & (material == 0)] = RED
    field[seen & (material == 1)] = BLUE
    colors = carry_color_to_unseen(field, seen, positions, slopes)

    assert np.array_equal(colors[seen], field[seen])
    for index, hue in ((0, RED), (1, BLUE)):
        unseen = ~seen & (material == index)
        assert unseen.sum() > 5000
        assert np.abs(chromaticity(colors[unseen]) - chromaticity(hue[None])).sum(axis=1).mean() < 0.03  # mixed at the eave only
    assert np.allclose(colors[~seen] @ LUMINANCE_WEIGHTS, field[~seen] @ LUMINANCE_WEIGHTS)


def test_slope_tells_the_roof_from_the_wall_under_it_that_position_alone_mixes_in():
    positions, slopes, material, seen = wall_under_a_roof()
    field = np.full((len(material), 3), 0.2)
    field[seen & (material == 0)] = at_luminance(RED, 0.2)
    field[seen & (material == 1)] = at_luminance(BLUE, 0.2)
    roof = ~seen & (material == 1)

    def roof_error(colors):
        return np.abs(chromaticity(colors[roof]) - chromaticity(BLUE[None])).sum(axis=1).mean()
    assert roof_error(carry_color_to_unseen(field, seen, positions, slopes)) < 0.04  # 0.03: the eave's rows
    assert roof_error(carry_color_to_unseen(field, seen, positions)) > 0.1  # 0.13: the wall's red mixed in


def test_the_hue_is_the_mean_over_many_seen_vertices_not_one_of_them():
    positions, _, _, seen = wall_under_a_roof()
    rng = np.random.default_rng(2)
    field = np.full((len(seen), 3), 0.2)
    noisy = RED * rng.uniform(0.8, 1.2, (seen.sum(), 3))  # one material, measured with noise
    field[seen] = noisy / (noisy @ LUMINANCE_WEIGHTS)[:, None] * 0.2
    colors = carry_color_to_unseen(field, seen, positions)
    unseen_chroma = chromaticity(colors[~seen])
    assert unseen_chroma.std(axis=0).max() < 0.05 * chromaticity(field[seen]).std(axis=0).max()
    assert np.abs(unseen_chroma.mean(axis=0) - chromaticity(field[seen]).mean(axis=0)).max() < 0.01
    assert seen.sum() > NUM_NEIGHBOURS


def test_hues_computed_once_a_cell_match_each_vertex_own_from_a_fraction_of_the_queries():
    positions, slopes, _, seen = wall_under_a_roof()
    height = positions[:, 2:] / 1.5
    field = at_luminance(RED, 0.2) * (1 - height) + at_luminance(BLUE, 0.2) * height  # red at the foot to blue at the ridge
    each_own = carry_color_to_unseen(field, seen, positions, slopes, representative_cell=None)
    once_a_cell = carry_color_to_unseen(field, seen, positions, slopes)

    spread = np.abs(chromaticity(each_own[~seen]) - chromaticity(each_own[~seen]).mean(axis=0)).sum(axis=1).mean()
    difference = np.abs(chromaticity(once_a_cell[~seen]) - chromaticity(each_own[~seen])).sum(axis=1)
    assert spread > 0.05  # the carried hue varies over the unseen half, so a hue given to the wrong vertex shows
    assert difference.mean() < 0.03 * spread and difference.max() < 0.2 * spread
    representatives = one_per_cell(search_space(positions, slopes)[~seen], REPRESENTATIVE_CELL)
    assert len(representatives) < 0.2 * (~seen).sum()


def test_one_point_is_kept_in_each_occupied_cell_the_first():
    lattice = np.stack(np.meshgrid(np.arange(25), np.arange(10), indexing="ij"), axis=-1).reshape(-1, 2) * 0.04 + 0.001
    points = np.random.default_rng(3).permutation(lattice)  # [250, 2]
    kept = one_per_cell(points, 0.1)
    cells = [tuple(cell) for cell in np.floor(points / 0.1).astype(int)]
    assert sorted(cells[index] for index in kept) == sorted(set(cells))  # one each (2 or 3 points a cell along each axis)
    assert all(cells.index(cells[index]) == index for index in kept)


def test_a_bright_unseen_vertex_keeps_the_hue_and_loses_luminance_instead():
    positions, material, _ = two_materials()
    seen = material == 0
    field = np.full((len(material), 3), 0.95)  # near white: red at that luminance would pass 1
    field[seen] = RED
    colors = carry_color_to_unseen(field, seen, positions)
    assert np.allclose(colors[~seen], RED / RED.max())


def test_without_any_seen_vertex_the_mesh_is_gray_at_the_fields_luminance():
    positions, material, rng = two_materials()
    field = rng.uniform(0.2, 0.9, (len(material), 3))
    colors = carry_color_to_unseen(field, np.zeros(len(field), dtype=bool), positions, rng.random(len(field)))
    assert np.allclose(colors, (field @ LUMINANCE_WEIGHTS)[:, None].repeat(3, axis=1))


def house_sdf(points: torch.Tensor) -> torch.Tensor:  # [n, 3] -> [n]: walls to z 0.2, a 40 degree gable roof over them
    walls = torch.stack([points[:, 0].abs() - 0.5, points[:, 1].abs() - 0.3, (points[:, 2] + 0.25).abs() - 0.45], -1)
    box = walls.clamp(min=0).norm(dim=-1) + walls.max(dim=-1).values.clamp(max=0)
    across, up = np.sin(ROOF_PITCH), np.cos(ROOF_PITCH)  # the roof planes' normal, across the ridge and up
    roof_planes = across * points[:, 1].abs() + up * (points[:, 2] - 0.2) - across * 0.3  # through the eaves
    roof = torch.maximum(roof_planes, torch.maximum(points[:, 0].abs() - 0.5, 0.2 - points[:, 2]))
    return torch.minimum(box, roof)


def test_slopes_of_a_marching_cubes_house_are_its_walls_and_its_roofs():
    mesh = extract_mesh(house_sdf, None, resolution=96, sphere_radius=None, progress=False)
    slopes = surface_slopes(mesh, np.array([0.0, 0.0, 1.0]))
    vertices = mesh.vertices
    inner = (np.abs(vertices[:, 0]) < 0.4)  # away from the gable ends
    walls = inner & (np.abs(np.abs(vertices[:, 1]) - 0.3) < 0.01) & (vertices[:, 2] > -0.6) & (vertices[:, 2] < 0.1)
    roofs = inner & (vertices[:, 2] > 0.28) & (vertices[:, 2] < 0.38)
    assert walls.sum() > 500 and roofs.sum() > 500
    assert np.median(slopes[walls]) < 0.05 and np.percentile(slopes[walls], 95) < 0.15
    assert np.median(np.abs(slopes[roofs] - np.cos(ROOF_PITCH))) < 0.03
    assert np.all((slopes >= 0) & (slopes <= 1 + 1e-9))


def test_smoothing_takes_out_the_marching_cubes_tilt_of_the_normals():
    mesh = extract_mesh(house_sdf, None, resolution=96, sphere_radius=None, progress=False)
    up = np.array([0.0, 0.0, 1.0])
    walls = (np.abs(mesh.vertices[:, 0]) < 0.4) & (np.abs(np.abs(mesh.vertices[:, 1]) - 0.3) < 0.01)
    walls &= (mesh.vertices[:, 2] > -0.5) & (mesh.vertices[:, 2] < 0.0)  # 10 cells from the creases, which the smoothing rounds
    rng = np.random.default_rng(0)
    mesh.vertices = mesh.vertices + rng.normal(0, 0.002, mesh.vertices.shape)  # a bumpy learned surface
    raw = np.abs(mesh.vertex_normals @ up)
    assert np.percentile(surface_slopes(mesh, up)[walls], 90) < 0.5 * np.percentile(raw[walls], 90)


def test_the_averaging_weighs_a_vertex_and_each_of_its_edge_neighbours_alike():
    icosahedron = trimesh.creation.icosahedron()  # closed: every vertex has 5 edge neighbours
    averaging = neighbour_averaging(np.asarray(icosahedron.faces), len(icosahedron.vertices)).toarray()
    neighbours = np.zeros_like(averaging)
    neighbours[tuple(icosahedron.edges_unique.T)] = neighbours[tuple(icosahedron.edges_unique[:, ::-1].T)] = 1
    assert np.allclose(averaging, (neighbours + np.eye(len(averaging))) / 6)


def test_the_cameras_up_is_their_average_up_and_none_when_they_point_every_way():
    rng = np.random.default_rng(0)
    world_up = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])
    poses = []
    for heading in rng.uniform(0, 2 * np.pi, 30):  # around a building, tilted a few degrees
        forward = np.cross(world_up, [np.cos(heading), np.sin(heading), 0.0])
        forward = forward / np.linalg.norm(forward) + rng.normal(0, 0.05, 3)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, world_up)
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)  # OpenCV: y down
        poses.append(np.c_[right, down, forward, rng.normal(size=3)])
    up = cameras_up(np.stack(poses))
    assert np.degrees(np.arccos(up @ world_up)) < 3.0
    rotations = Rotation.random(30, random_state=0).as_matrix()  # every way, as round a hand-held object
    assert cameras_up(np.concatenate([rotations, np.zeros((30, 3, 1))], axis=2)) is None


@pytest.mark.parametrize("slopes", [None, "flat"])
def test_a_scene_of_one_slope_is_carried_by_position(slopes):
    positions, material, rng = two_materials(count=4000)
    seen = material == 0
    field = np.full((len(material), 3), 0.2)
    field[seen] = at_luminance(RED, 0.2)
    carried = carry_color_to_unseen(field, seen, positions, None if slopes is None else np.full(len(seen), 0.7))
    assert np.allclose(chromaticity(carried[~seen]), chromaticity(RED[None]), atol=1e-9)
