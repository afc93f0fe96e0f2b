"""Color where no color photo sees the surface: the mean hue measured on the seen vertices most
like it (in position and material features), at the vertex's own luminance; gray where none is seen."""

import numpy as np

from cpast_studio.exporter.carried_color import NUM_NEIGHBOURS, carry_color_to_unseen
from cpast_studio.utils.colors import LUMINANCE_WEIGHTS

RED, BLUE = np.array([0.8, 0.2, 0.1]), np.array([0.1, 0.2, 0.7])


def chromaticity(colors: np.ndarray) -> np.ndarray:
    return colors / colors.sum(axis=1, keepdims=True)


def two_materials(count=2000, seed=0):
    """Vertices of two materials side by side (x below or above 1) on a plane, [v, 3]; [v, 2]
    features that tell them apart, with noise; [v] material."""
    rng = np.random.default_rng(seed)
    material = rng.integers(0, 2, count)
    positions = np.c_[material + rng.random(count), rng.random(count), np.zeros(count)]
    features = material[:, None] + 0.1 * rng.normal(size=(count, 2))
    return positions, features, material, rng


def test_each_unseen_vertex_takes_the_hue_measured_on_its_material_at_its_own_luminance():
    positions, features, material, rng = two_materials()
    seen = rng.random(len(material)) < 0.3
    field = rng.uniform(0.05, 0.3, (len(material), 3))  # invented hues, dark enough for red to fit
    field[seen & (material == 0)] = RED
    field[seen & (material == 1)] = BLUE
    colors = carry_color_to_unseen(field, seen, positions, features)

    assert np.array_equal(colors[seen], field[seen])
    for index, hue in ((0, RED), (1, BLUE)):
        unseen = ~seen & (material == index)
        assert unseen.sum() > 100
        assert np.allclose(chromaticity(colors[unseen]), chromaticity(hue[None]), atol=1e-9)
    assert np.allclose(colors[~seen] @ LUMINANCE_WEIGHTS, field[~seen] @ LUMINANCE_WEIGHTS)


def test_the_hue_is_the_mean_over_the_nearest_seen_vertices_not_one_of_them():
    positions, features, material, rng = two_materials()
    seen = material == 0
    field = np.full((len(material), 3), 0.2)
    noisy = RED * rng.uniform(0.8, 1.2, (seen.sum(), 3))  # one material, measured with noise
    field[seen] = noisy / (noisy @ LUMINANCE_WEIGHTS)[:, None] * 0.2
    colors = carry_color_to_unseen(field, seen, positions, features)
    unseen_chroma = chromaticity(colors[~seen])
    assert unseen_chroma.std(axis=0).max() < 0.25 * chromaticity(field[seen]).std(axis=0).max()
    assert np.abs(unseen_chroma.mean(axis=0) - chromaticity(field[seen]).mean(axis=0)).max() < 0.01
    assert seen.sum() > NUM_NEIGHBOURS


def test_a_bright_unseen_vertex_keeps_the_hue_and_loses_luminance_instead():
    positions, features, material, _ = two_materials()
    seen = material == 0
    field = np.full((len(material), 3), 0.95)  # near white: red at that luminance would pass 1
    field[seen] = RED
    colors = carry_color_to_unseen(field, seen, positions, features)
    assert np.allclose(colors[~seen], RED / RED.max())


def test_without_any_seen_vertex_the_mesh_is_gray_at_the_fields_luminance():
    positions, features, material, rng = two_materials()
    field = rng.uniform(0.2, 0.9, (len(material), 3))
    colors = carry_color_to_unseen(field, np.zeros(len(field), dtype=bool), positions, features)
    assert np.allclose(colors, (field @ LUMINANCE_WEIGHTS)[:, None].repeat(3, axis=1))


def test_features_tell_apart_materials_that_position_alone_mixes():
    positions, features, material, rng = two_materials()
    positions[:, 0] = rng.random(len(material))  # the two materials interleaved in space
    seen = rng.random(len(material)) < 0.3
    field = np.full((len(material), 3), 0.2)
    field[seen & (material == 0)] = RED / (RED @ LUMINANCE_WEIGHTS) * 0.2
    field[seen & (material == 1)] = BLUE / (BLUE @ LUMINANCE_WEIGHTS) * 0.2
    red_error = lambda colors: np.abs(chromaticity(colors[~seen & (material == 0)]) - chromaticity(RED[None])).sum(axis=1).mean()  # noqa: E731
    assert red_error(carry_color_to_unseen(field, seen, positions, features)) < 0.02
    assert red_error(carry_color_to_unseen(field, seen, positions)) > 0.2  # half of the neighbours are blue
