"""Per-image point lists over all images, and the lists of a split's images."""

import numpy as np

from cpast_dataparser.point_visibility import ObservedPoints, lists_from_observations


def observed(list_of_image):
    offsets, point_indices = lists_from_observations(
        np.array([0, 2, 1, 2, 0, 3, 3]), np.array([1, 1, 0, 0, 0, -1, 1]), num_lists=3
    )
    return ObservedPoints(np.zeros((4, 3), np.float32), np.zeros((4, 3), np.uint8), offsets, point_indices, np.array(list_of_image))


def per_image(cloud):
    return [cloud.indices_visible_from(i).tolist() for i in range(cloud.num_images)]


def test_lists_are_sorted_without_repeats_and_drop_no_image():
    points = observed([0, 1, 2])
    assert points.offsets.tolist() == [0, 3, 6, 6] and points.point_indices.dtype == np.int32
    assert per_image(points.for_images(np.arange(3))) == [[0, 1, 2], [0, 2, 3], []]
    offsets, indices = lists_from_observations(np.array([5, 5, 4]), np.array([0, 0, 0]), 1)
    assert offsets.tolist() == [0, 2] and indices.tolist() == [4, 5]


def test_a_split_takes_its_images_lists_in_its_order():
    points = observed([1, -1, 0, 2])  # image 1 has no list (not in the dense model)
    assert per_image(points.for_images(np.array([3, 0, 2, 1]))) == [[], [0, 2, 3], [0, 1, 2], []]


def test_consecutive_lists_are_not_copied():
    points = observed([0, 1, 2])
    cloud = points.for_images(np.array([0, 1]))
    assert np.shares_memory(cloud.point_indices.numpy(), points.point_indices)
