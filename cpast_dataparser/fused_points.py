"""COLMAP's dense point cloud: fused.ply (points) and fused.ply.vis (which images see each one).

fused.ply: a PLY file, `binary_little_endian`, `binary_big_endian` or `ascii`, whose `vertex`
element has at least float x, y, z (COLMAP adds nx, ny, nz and uchar red, green, blue). The
property list is read from the header, not assumed.

fused.ply.vis: uint64 num_points, then for each point a uint32 count n and n uint32 image
indices (all little-endian); an index is the position of the image among the dense model's
registered images in image_id order.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import List, Tuple

import numpy as np

from cpast_studio.utils.errors import CpastUserError

PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
PLY_FORMATS = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "ascii"}
COLOR_PROPERTIES = (("red", "green", "blue"), ("diffuse_red", "diffuse_green", "diffuse_blue"))


@dataclass
class PlyElement:
    name: str
    count: int
    properties: List[Tuple[str, str]]  # (name, PLY type); list properties are refused


@dataclass
class DensePoints:
    positions: np.ndarray  # [num_points, 3], float64, COLMAP world frame
    colors: np.ndarray  # [num_points, 3], uint8 (0 when the file has no colors)


@dataclass
class PointVisibility:
    """Flattened fused.ply.vis: observation k is point `points[k]` seen by `image_indices[k]`."""

    num_points: int
    points: np.ndarray  # [num_observations], int64
    image_indices: np.ndarray  # [num_observations], int64: dense model image position


def read_fused_ply(path: Path) -> DensePoints:
    """Positions and colors of the vertex element of a PLY file."""
    data = _read_bytes(path)
    header_end = data.find(b"end_header")
    if not data.startswith(b"ply") or header_end < 0:
        raise CpastUserError(f"{path}: not a PLY file (no 'ply' ... 'end_header' header).")
    body_start = data.index(b"\n", header_end) + 1
    file_format, elements = _parse_ply_header(data[:header_end].decode("ascii", errors="replace"), path)
    vertices = _read_vertex_element(data, body_start, file_format, elements, path)
    names = vertices.dtype.names
    if not {"x", "y", "z"} <= set(names):
        raise CpastUserError(f"{path}: the vertex element has no x, y, z properties.")
    positions = np.stack([vertices[axis].astype(np.float64) for axis in "xyz"], axis=1)  # [n, 3]
    if not np.all(np.isfinite(positions)):
        raise CpastUserError(f"{path}: {int((~np.isfinite(positions).all(1)).sum())} points are NaN or infinite.")
    colors = np.zeros((len(positions), 3), dtype=np.uint8)
    for channels in COLOR_PROPERTIES:
        if set(channels) <= set(names):
            colors = np.stack([np.clip(vertices[c], 0, 255).astype(np.uint8) for c in channels], axis=1)
            break
    return DensePoints(positions, colors)


def read_visibility(path: Path, num_points: int, num_images: int) -> PointVisibility:
    """Parse fused.ply.vis, checking it against the PLY's point count and the dense model's
    number of registered images."""
    data = _read_bytes(path)
    if len(data) < 8 or (len(data) - 8) % 4 != 0:
        raise CpastUserError(f"{path}: truncated or malformed .vis file ({len(data)} bytes).")
    stored_points = int(np.frombuffer(data, dtype="<u8", count=1)[0])
    if stored_points != num_points:
        raise CpastUserError(f"{path}: lists {stored_points} points but the PLY file has {num_points}.")
    words = np.frombuffer(data, dtype="<u4", offset=8)  # [num_words]: counts and indices
    count_positions = _count_positions(words, stored_points, path)  # [num_points]
    counts = words[count_positions].astype(np.int64)  # [num_points]
    is_index = np.ones(len(words), dtype=bool)
    is_index[count_positions] = False
    image_indices = words[is_index].astype(np.int64)  # [num_observations]
    if image_indices.size and int(image_indices.max()) >= num_images:
        raise CpastUserError(
            f"{path}: image index {int(image_indices.max())} out of range: the dense model has "
            f"{num_images} registered images."
        )
    points = np.repeat(np.arange(stored_points, dtype=np.int64), counts)
    return PointVisibility(stored_points, points, image_indices)


def _count_positions(words: np.ndarray, num_points: int, path: Path) -> np.ndarray:
    """Word index of each point's count. Each count says where the next one is, so this is a
    walk; it runs over a memoryview (plain Python ints), ~0.1 s per million points."""
    view = memoryview(np.ascontiguousarray(words)).cast("B").cast("I")
    num_words = len(view)
    positions = [0] * num_points
    position = 0
    try:
        for point in range(num_points):
            positions[point] = position
            position += view[position] + 1
    except IndexError:
        raise CpastUserError(f"{path}: truncated .vis file (ends inside point {point} of {num_points}).") from None
    if position != num_words:
        problem = "truncated" if position > num_words else f"{num_words - position} extra words at the end"
        raise CpastUserError(f"{path}: malformed .vis file ({problem}).")
    return np.array(positions, dtype=np.int64)


def _parse_ply_header(header: str, path: Path):
    """(numpy byte order '<' / '>' or 'ascii', [PlyElement])."""
    file_format = None
    elements: List[PlyElement] = []
    for line in header.splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2 and words[1] in PLY_FORMATS:
            file_format = PLY_FORMATS[words[1]]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append(PlyElement(words[1], int(words[2]), []))
        elif words[0] == "property" and elements and len(words) == 3 and words[1] in PLY_TYPES:
            elements[-1].properties.append((words[2], words[1]))
        elif words[0] == "property" and elements and words[1] == "list":
            elements[-1].properties.append((words[-1], "list"))
        else:
            raise CpastUserError(f"{path}: unsupported PLY header line {line!r}.")
    if file_format is None:
        raise CpastUserError(f"{path}: PLY header has no supported 'format' line.")
    return file_format, elements


def _read_vertex_element(data: bytes, body_start: int, file_format: str, elements: List[PlyElement], path: Path) -> np.ndarray:
    offset = 0  # bytes (binary) or lines (ascii) of the elements before the vertices
    for element in elements:
        if any(kind == "list" for _, kind in element.properties):
            if element.name == "vertex":
                raise CpastUserError(f"{path}: PLY vertex element with list properties is not supported.")
            raise CpastUserError(f"{path}: PLY element {element.name!r} before the vertices has list properties.")
        if element.name == "vertex":
            return _read_element(data, body_start, offset, file_format, element, path)
        offset += element.count * (1 if file_format == "ascii" else _element_dtype(element, "<").itemsize)
    raise CpastUserError(f"{path}: PLY file has no vertex element.")


def _element_dtype(element: PlyElement, byte_order: str) -> np.dtype:
    return np.dtype([(name, byte_order + PLY_TYPES[kind]) for name, kind in element.properties])


def _read_element(data: bytes, body_start: int, offset: int, file_format: str, element: PlyElement, path: Path) -> np.ndarray:
    if file_format == "ascii":
        dtype = _element_dtype(element, "<")
        lines = data[body_start:].split(b"\n", offset + element.count)[offset : offset + element.count]
        values = np.array(b" ".join(lines).split(), dtype=np.float64)
        if len(lines) < element.count or values.size != element.count * len(dtype.names):
            raise CpastUserError(f"{path}: truncated or malformed ASCII PLY ({element.count} vertices expected).")
        table = values.reshape(element.count, len(dtype.names))
        vertices = np.empty(element.count, dtype=dtype)
        for column, name in enumerate(dtype.names):
            vertices[name] = table[:, column]
        return vertices
    dtype = _element_dtype(element, file_format)
    start = body_start + offset
    if len(data) < start + element.count * dtype.itemsize:
        raise CpastUserError(f"{path}: truncated PLY file ({element.count} vertices of {dtype.itemsize} bytes expected).")
    return np.frombuffer(data, dtype=dtype, count=element.count, offset=start)


def _read_bytes(path: Path) -> bytes:
    if not path.is_file():
        raise CpastUserError(f"{path}: file not found.")
    return path.read_bytes()
