"""COLMAP's dense point cloud: fused.ply (points) and fused.ply.vis (which images see each one).

fused.ply: a PLY file, `binary_little_endian`, `binary_big_endian` or `ascii`, whose `vertex`
element has at least float x, y, z (COLMAP adds nx, ny, nz and uchar red, green, blue). The
property list is read from the header, not assumed.

fused.ply.vis: uint64 num_points, then for each point a uint32 count n and n uint32 image
indices (all little-endian); an index is the position of the image among the dense model's
registered images in image_id order.
"""

from __future__ import annotations

import array
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import List, Tuple

import numpy as np

from cpast_studio.utils.errors import CpastUserError
from cpast_studio.utils.progress import progress_bar

PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
PLY_FORMATS = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "ascii"}
VIS_CHUNK_WORDS = 1 << 22  # 16 MiB of fused.ply.vis read at a time (the chunk's work arrays: ~10x that)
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
    """fused.ply.vis by image (CSR): image k of the dense model sees
    `point_indices[offsets[k]:offsets[k + 1]]`, in increasing order, each point once."""

    num_points: int
    offsets: np.ndarray  # [num_images + 1], int64
    point_indices: np.ndarray  # [num_observations], int32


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


def read_visibility(path: Path, num_points: int, num_images: int, max_points_per_image: int = 0,
                    chunk_words: int = VIS_CHUNK_WORDS) -> PointVisibility:
    """Parse fused.ply.vis into per-image point lists, checking it against the PLY's point count
    and the dense model's number of registered images. The file is streamed, `chunk_words`
    words at a time, three times (the counts, the images' totals, the lists): memory holds the
    lists (4 bytes an observation) and one chunk, never the whole file. With
    `max_points_per_image` > 0, an image that lists more keeps every k-th of its points (in the
    file's order), so that the lists stay under num_images * max_points_per_image entries."""
    size = path.stat().st_size if path.is_file() else None
    if size is None:
        raise CpastUserError(f"{path}: file not found.")
    if size < 8 or (size - 8) % 4 != 0:
        raise CpastUserError(f"{path}: truncated or malformed .vis file ({size} bytes).")
    stored_points = int(np.fromfile(path, dtype="<u8", count=1)[0])
    if stored_points != num_points:
        raise CpastUserError(f"{path}: lists {stored_points} points but the PLY file has {num_points}.")
    if num_points >= 2**31:
        raise CpastUserError(f"{path}: {num_points} points; at most 2^31 - 1 are supported.")
    with progress_bar(None, f"Reading {path.name} (counts)", total=num_points, unit="point") as bar:
        counts = _point_counts(path, stored_points, (size - 8) // 4, chunk_words, bar)  # [num_points]
    per_image = np.zeros(num_images, dtype=np.int64)
    with progress_bar(None, f"Reading {path.name} (images' totals)", total=num_points, unit="point") as bar:
        for points, images in _observation_chunks(path, counts, chunk_words):
            if images.size and int(images.max()) >= num_images:
                raise CpastUserError(
                    f"{path}: image index {int(images.max())} out of range: the dense model has {num_images} registered images."
                )
            per_image += np.bincount(images, minlength=num_images)
            bar.update(int(points[-1]) + 1 - bar.n if len(points) else 0)
    stride = np.maximum(1, -(-per_image // max_points_per_image)) if max_points_per_image > 0 else np.ones_like(per_image)
    offsets = np.concatenate([[0], np.cumsum(-(-per_image // stride))]).astype(np.int64)  # [num_images + 1], kept lists
    point_indices = np.empty(int(offsets[-1]), dtype=np.int32)
    rank_start = np.zeros(num_images, dtype=np.int64)  # [num_images]: each image's observations so far
    with progress_bar(None, f"Reading {path.name} (lists)", total=num_points, unit="point") as bar:
        for points, images in _observation_chunks(path, counts, chunk_words):
            # by image, points still increasing (radix sort for 16-bit image indices)
            order = np.argsort(images.astype(np.uint16) if num_images <= 2**16 else images, kind="stable")
            chunk_per_image = np.bincount(images, minlength=num_images)
            sorted_images = images[order]
            ranks = rank_start[sorted_images] + np.arange(len(order)) - (np.cumsum(chunk_per_image) - chunk_per_image)[sorted_images]
            kept = ranks % stride[sorted_images] == 0
            slots = offsets[sorted_images[kept]] + ranks[kept] // stride[sorted_images[kept]]
            point_indices[slots] = points[order[kept]]
            rank_start += chunk_per_image
            bar.update(int(points[-1]) + 1 - bar.n if len(points) else 0)
        offsets, point_indices = unique_within_lists(offsets, point_indices)
        bar.set_postfix_str(f"{len(point_indices):,} observations in {num_images:,} images' lists")
    if (stride > 1).any():
        print(f"note: {path}: {int((stride > 1).sum())} image(s) list more than {max_points_per_image:,} points; "
              f"every k-th is kept (up to k = {int(stride.max())})", file=sys.stderr)
    return PointVisibility(stored_points, offsets, point_indices)


def unique_within_lists(offsets: np.ndarray, point_indices: np.ndarray):
    """CSR lists sorted within each list, with repeated entries dropped (a point listed twice for
    one image); the same arrays when there is none."""
    repeated = np.zeros(len(point_indices), dtype=bool)
    repeated[1:] = point_indices[1:] == point_indices[:-1]
    repeated[offsets[:-1][offsets[:-1] < len(point_indices)]] = False  # a list's first entry is never a repeat
    if not repeated.any():
        return offsets, point_indices
    list_of_entry = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    kept_per_list = np.bincount(list_of_entry[~repeated], minlength=len(offsets) - 1)
    return np.concatenate([[0], np.cumsum(kept_per_list)]).astype(np.int64), point_indices[~repeated]


def _point_counts(path: Path, num_points: int, num_words: int, chunk_words: int, bar) -> np.ndarray:
    """[num_points] uint32: each point's count of images. Each count says where the next one is,
    so this is a walk; it runs chunk by chunk over memoryviews (plain Python ints), ~0.1 s per
    million points."""
    counts = array.array("I", bytes(4 * num_points))
    position, point = 0, 0  # word index (after the header) of the next count
    with open(path, "rb") as file:
        for chunk_start in range(0, num_words, chunk_words):
            file.seek(8 + 4 * chunk_start)
            view = memoryview(file.read(4 * chunk_words)).cast("I")
            chunk_end = chunk_start + len(view)
            while position < chunk_end and point < num_points:
                count = view[position - chunk_start]
                counts[point] = count
                position += count + 1
                point += 1
            bar.update(point - bar.n)
    if point < num_points or position > num_words:
        raise CpastUserError(f"{path}: truncated .vis file (ends inside point {min(point, num_points - 1)} of {num_points}).")
    if position != num_words:
        raise CpastUserError(f"{path}: malformed .vis file ({num_words - position} extra words at the end).")
    return np.frombuffer(counts, dtype=np.uint32)


def _observation_chunks(path: Path, counts: np.ndarray, chunk_words: int):
    """(point indices int32 [k], image indices uint32 [k]) of about chunk_words words at a time,
    whole points each."""
    list_ends = np.cumsum(counts.astype(np.int64) + 1)  # [num_points]: word after each point's list
    first = 0
    while first < len(counts):
        word_start = int(list_ends[first - 1]) if first else 0
        last = max(int(np.searchsorted(list_ends, word_start + chunk_words, side="right")), first + 1)
        words = np.fromfile(path, dtype="<u4", count=int(list_ends[last - 1]) - word_start, offset=8 + 4 * word_start)
        is_count = np.zeros(len(words), dtype=bool)
        is_count[list_ends[first:last] - counts[first:last] - 1 - word_start] = True
        yield np.repeat(np.arange(first, last, dtype=np.int32), counts[first:last]), words[~is_count]
        first = last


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
