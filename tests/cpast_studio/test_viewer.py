"""The viewer's helpers: free ports and camera orientations."""

import socket

import numpy as np

from cpast_studio.viewer.viewer import free_port, rotation_matrix_to_wxyz


def test_free_port_skips_a_port_in_use():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        assert free_port("127.0.0.1", port) != port


def test_rotation_to_quaternion_round_trip():
    angle = 0.7
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    w, x, y, z = rotation_matrix_to_wxyz(rotation)
    assert np.allclose([w, x, y, z], [np.cos(angle / 2), 0, 0, np.sin(angle / 2)])
