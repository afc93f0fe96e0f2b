"""Analytic convex solids: exact vectorized ray casting and meshing.

Every part of a synthetic building is a convex solid written as the
intersection of simple constraints: half-spaces, vertical infinite cylinders
and balls. A ray enters a convex solid at the latest entry over its
constraints and leaves at the earliest exit, so one generic routine casts rays
against boxes, prisms, pyramids, columns, half-cylinders and domes alike.

All coordinates are in the building's local frame (metres, z up, the main
facade facing -y). Rays must have unit directions.
"""

from dataclasses import dataclass, field

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from .materials import encode_srgb

_PARALLEL_EPS = 1e-12
GRID_SPACING = 0.7  # structured meshes use cells of 0.7 max_edge, so their diagonals stay below max_edge


@dataclass
class HalfSpaces:
    """Points x with normals @ x <= offsets (unit outward normals)."""

    normals: np.ndarray  # [num_planes, 3]
    offsets: np.ndarray  # [num_planes]

    def intervals(self, origins, dirs):
        """Ray parameter interval inside all planes, and the entry normal."""
        denom = dirs @ self.normals.T  # [num_rays, num_planes]
        room = self.offsets[None, :] - origins @ self.normals.T  # >= 0: origin inside the plane
        with np.errstate(divide="ignore", invalid="ignore"):
            t_plane = room / denom
        t_enter_all = np.where(denom < -_PARALLEL_EPS, t_plane, -np.inf)
        t_exit_all = np.where(denom > _PARALLEL_EPS, t_plane, np.inf)
        parallel_outside = (np.abs(denom) <= _PARALLEL_EPS) & (room < 0)
        entry_plane = np.argmax(t_enter_all, axis=1)  # [num_rays]
        t_enter = np.take_along_axis(t_enter_all, entry_plane[:, None], axis=1)[:, 0]
        t_exit = t_exit_all.min(axis=1)
        t_exit[parallel_outside.any(axis=1)] = -np.inf
        return t_enter, t_exit, self.normals[entry_plane]

    def signed_distance(self, points):
        """Largest plane distance (0 on the surface) and its normal."""
        dist = points @ self.normals.T - self.offsets[None, :]  # [num_points, num_planes]
        nearest = np.argmax(dist, axis=1)
        return dist[np.arange(len(points)), nearest], self.normals[nearest]


@dataclass
class AxisAlignedSlabs:
    """Points with lo <= x <= hi per axis (an axis-aligned box, cheaper than six half-spaces)."""

    lo: np.ndarray  # [3]
    hi: np.ndarray  # [3]

    def intervals(self, origins, dirs):
        with np.errstate(divide="ignore", invalid="ignore"):
            inverse = 1.0 / dirs  # [num_rays, 3]; inf for axis-parallel rays
            t_lo, t_hi = (self.lo - origins) * inverse, (self.hi - origins) * inverse
        t_near, t_far = np.fmin(t_lo, t_hi), np.fmax(t_lo, t_hi)
        entry_axis = np.argmax(t_near, axis=1)
        rows = np.arange(len(origins))
        normals = np.zeros((len(origins), 3))
        normals[rows, entry_axis] = -np.sign(dirs[rows, entry_axis])
        return t_near[rows, entry_axis], t_far.min(axis=1), normals

    def signed_distance(self, points):
        outside = np.maximum(self.lo - points, points - self.hi)  # [num_points, 3]
        axis = np.argmax(outside, axis=1)
        rows = np.arange(len(points))
        normals = np.zeros((len(points), 3))
        normals[rows, axis] = np.where(points[rows, axis] > (self.lo + self.hi)[axis] / 2, 1.0, -1.0)
        return outside[rows, axis], normals


@dataclass
class VerticalCylinder:
    """Points whose horizontal distance to center_xy is <= radius."""

    center_xy: np.ndarray  # [2]
    radius: float

    def intervals(self, origins, dirs):
        rel = origins[:, :2] - self.center_xy  # [num_rays, 2]
        a = np.sum(dirs[:, :2] ** 2, axis=1)
        b = np.sum(rel * dirs[:, :2], axis=1)
        c = np.sum(rel**2, axis=1) - self.radius**2
        t_enter, t_exit = _solve_interval(a, b, c)
        hit_xy = rel + t_enter[:, None] * dirs[:, :2]
        normals = np.concatenate([hit_xy / self.radius, np.zeros((len(origins), 1))], axis=1)
        return t_enter, t_exit, normals

    def signed_distance(self, points):
        rel = points[:, :2] - self.center_xy
        dist_xy = np.linalg.norm(rel, axis=1)
        normals = np.concatenate([rel / np.maximum(dist_xy, 1e-12)[:, None], np.zeros((len(points), 1))], 1)
        return dist_xy - self.radius, normals


@dataclass
class Ball:
    """Points within radius of center."""

    center: np.ndarray  # [3]
    radius: float

    def intervals(self, origins, dirs):
        rel = origins - self.center  # [num_rays, 3]
        b = np.sum(rel * dirs, axis=1)
        c = np.sum(rel**2, axis=1) - self.radius**2
        t_enter, t_exit = _solve_interval(np.ones_like(b), b, c)
        normals = (rel + t_enter[:, None] * dirs) / self.radius
        return t_enter, t_exit, normals

    def signed_distance(self, points):
        rel = points - self.center
        dist = np.linalg.norm(rel, axis=1)
        return dist - self.radius, rel / np.maximum(dist, 1e-12)[:, None]


def _solve_interval(a, b, c):
    """Interval where a t^2 + 2 b t + c <= 0 (a >= 0); empty is (inf, -inf)."""
    disc = b**2 - a * c
    degenerate = a < _PARALLEL_EPS  # ray parallel to the axis: inside for all t or never
    safe_a = np.where(degenerate, 1.0, a)
    root = np.sqrt(np.maximum(disc, 0.0))
    t_enter = np.where(disc >= 0, (-b - root) / safe_a, np.inf)
    t_exit = np.where(disc >= 0, (-b + root) / safe_a, -np.inf)
    t_enter = np.where(degenerate, np.where(c <= 0, -np.inf, np.inf), t_enter)
    t_exit = np.where(degenerate, np.where(c <= 0, np.inf, -np.inf), t_exit)
    return t_enter, t_exit


@dataclass
class Solid:
    """A convex solid: intersection of constraints, plus points spanning its hull.

    `hull_points` are points on the boundary whose convex hull is the mesh of
    the solid (exact for polyhedra, a fine polygonal approximation for curved
    parts); boxes and cylinders set `base_mesh` to build a structured mesh
    instead. `material` gives the albedo; `part` names the part ("dome", ...).
    """

    constraints: list
    hull_points: np.ndarray  # [num_hull_points, 3]
    material: object = None
    part: str = ""
    base_mesh: object = None  # optional callable max_edge -> (vertices, faces) replacing the hull
    bound_center: np.ndarray = field(init=False)
    bound_radius: float = field(init=False)

    def __post_init__(self):
        lo, hi = self.hull_points.min(axis=0), self.hull_points.max(axis=0)
        self.bound_center = (lo + hi) / 2
        self.bound_radius = float(np.linalg.norm(self.hull_points - self.bound_center, axis=1).max()) * 1.01

    def intersect(self, origins, dirs):
        """Entry distance (inf when missed or when the ray starts inside) and normal."""
        t_enter = np.full(len(origins), -np.inf)
        t_exit = np.full(len(origins), np.inf)
        normals = np.zeros((len(origins), 3))
        for constraint in self.constraints:
            c_enter, c_exit, c_normal = constraint.intervals(origins, dirs)
            later = c_enter > t_enter
            t_enter = np.where(later, c_enter, t_enter)
            normals[later] = c_normal[later]
            t_exit = np.minimum(t_exit, c_exit)
        hit = (t_enter <= t_exit) & (t_enter > 0)
        return np.where(hit, t_enter, np.inf), normals

    def normal_at(self, points):
        """Outward normal of the constraint the (boundary) points lie on."""
        best_dist = np.full(len(points), -np.inf)
        normals = np.zeros((len(points), 3))
        for constraint in self.constraints:
            dist, c_normal = constraint.signed_distance(points)
            closer = dist > best_dist
            best_dist = np.where(closer, dist, best_dist)
            normals[closer] = c_normal[closer]
        return normals

    def contains(self, points):
        """[num] bool: strictly inside every constraint."""
        return np.all([constraint.signed_distance(points)[0] < 0 for constraint in self.constraints], axis=0)

    def to_mesh(self, max_edge):
        """Watertight triangle mesh with per-vertex albedo colours, sRGB-encoded.

        The photos store gamma-encoded values (develop: gamma 1.8-2.6) and mesh viewers read 8-bit
        vertex colours as sRGB, so a reconstruction from the photos is compared with the albedo
        as it looks: in linear RGB the red dome's chromaticity is (0.75, 0.15, 0.10), in the
        photos and in sRGB (0.53, 0.26, 0.21)."""
        if self.base_mesh is not None:
            vertices, faces = self.base_mesh(max_edge)
        else:
            hull = trimesh.convex.convex_hull(self.hull_points)
            vertices, faces = hull.vertices, hull.faces
        vertices, faces = bisect_long_edges(vertices, faces, max_edge)
        albedo = self.material.albedo(vertices, self.normal_at(vertices))  # [num_vertices, 3] in [0, 1]
        colors = np.concatenate([np.round(encode_srgb(albedo) * 255), np.full((len(vertices), 1), 255)], axis=1)
        return trimesh.Trimesh(vertices, faces, vertex_colors=colors.astype(np.uint8), process=False)


def bisect_long_edges(vertices, faces, max_edge):
    """Conforming longest-edge bisection until no edge is longer than max_edge.

    Each triangle claims its longest edge; an edge claimed by both of its
    triangles is split at its midpoint, splitting both triangles in two, so
    the mesh stays watertight and skinny triangles are cut across (far fewer
    triangles than uniform 1-to-4 subdivision).
    """
    vertices, faces = np.asarray(vertices, dtype=float), np.asarray(faces)
    while True:
        corners = faces[:, [[0, 1], [1, 2], [2, 0]]]  # [num_faces, 3, 2]
        sorted_pairs = np.sort(corners.reshape(-1, 2), axis=1)
        edges, edge_of_corner = np.unique(sorted_pairs, axis=0, return_inverse=True)  # [num_edges, 2]
        edge_of_corner = edge_of_corner.reshape(-1, 3)  # [num_faces, 3]
        length = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
        length = length * (1 + 1e-9 * np.arange(len(edges)) / len(edges))  # break ties
        local = np.argmax(length[edge_of_corner], axis=1)  # [num_faces] longest edge of each face
        claimed = edge_of_corner[np.arange(len(faces)), local]
        too_long = length[claimed] > max_edge
        if not too_long.any():
            return vertices, faces
        claims = np.bincount(claimed[too_long], minlength=len(edges))
        split_edges = np.flatnonzero(claims == 2)
        new_vertex = np.full(len(edges), -1)
        new_vertex[split_edges] = len(vertices) + np.arange(len(split_edges))
        vertices = np.concatenate([vertices, vertices[edges[split_edges]].mean(axis=1)])
        split = too_long & (new_vertex[claimed] >= 0)
        # rotate each split face so its claimed edge runs from corner 0 to corner 1, then halve it
        rolled = faces[split][np.arange(split.sum())[:, None], (local[split, None] + np.arange(3)) % 3]
        middle = new_vertex[claimed[split]]
        halves = np.concatenate([np.stack([rolled[:, 0], middle, rolled[:, 2]], 1),
                                 np.stack([middle, rolled[:, 1], rolled[:, 2]], 1)])
        faces = np.concatenate([faces[~split], halves])


def cast_rays(solids, origins, dirs):
    """Nearest hit of each ray among the solids.

    Returns t [num_rays] (inf on a miss), solid index [num_rays] (-1 on a miss)
    and unit surface normals [num_rays, 3]. Rays are culled by bounding
    spheres: first of groups of nearby small solids, then of each solid.
    """
    best_t = np.full(len(origins), np.inf)
    best_solid = np.full(len(origins), -1)
    best_normal = np.zeros((len(origins), 3))
    for group in _culling_groups(solids):
        center, radius = _enclosing_sphere([solids[i] for i in group])
        group_rays = _rays_near_sphere(origins, dirs, center, radius, best_t)
        for index in group:
            solid = solids[index]
            near = _rays_near_sphere(origins[group_rays], dirs[group_rays], solid.bound_center, solid.bound_radius,
                                     best_t[group_rays])
            candidates = group_rays[near]
            if len(candidates) == 0:
                continue
            t, normal = solid.intersect(origins[candidates], dirs[candidates])
            closer = t < best_t[candidates]
            rays = candidates[closer]
            best_t[rays] = t[closer]
            best_solid[rays] = index
            best_normal[rays] = normal[closer]
    return best_t, best_solid, best_normal


def _culling_groups(solids, group_size=6, large_radius=10.0):
    """Lists of solid indices: large solids alone, small ones in spatially compact groups (median splits)."""
    large = [[i] for i, s in enumerate(solids) if s.bound_radius >= large_radius]
    small = [i for i, s in enumerate(solids) if s.bound_radius < large_radius]
    groups, pending = [], [small] if small else []
    while pending:
        indices = pending.pop()
        if len(indices) <= group_size:
            groups.append(indices)
            continue
        centers = np.array([solids[i].bound_center for i in indices])
        order = np.argsort(centers[:, np.argmax(np.ptp(centers, axis=0))], kind="stable")
        half = len(indices) // 2
        pending += [[indices[i] for i in order[:half]], [indices[i] for i in order[half:]]]
    return large + groups


def _enclosing_sphere(solids):
    lo = np.min([s.bound_center - s.bound_radius for s in solids], axis=0)
    hi = np.max([s.bound_center + s.bound_radius for s in solids], axis=0)
    center = (lo + hi) / 2
    return center, max(np.linalg.norm(s.bound_center - center) + s.bound_radius for s in solids)


def _rays_near_sphere(origins, dirs, center, radius, max_t):
    """Indices of rays that touch the sphere before max_t."""
    rel = origins - center
    b = np.einsum("ij,ij->i", rel, dirs)
    c = np.einsum("ij,ij->i", rel, rel) - radius**2
    disc = b**2 - c
    root = np.sqrt(np.maximum(disc, 0.0))
    touch = (disc >= 0) & (-b + root > 0) & (-b - root < max_t)
    return np.flatnonzero(touch)


# ----------------------------------------------------------------- shapes


def polyhedron(vertices, **kwargs):
    """Convex hull of the given vertices [num_vertices, 3]."""
    vertices = np.asarray(vertices, dtype=float)
    equations = np.unique(np.round(ConvexHull(vertices).equations, 9), axis=0)  # [num_planes, 4]: n, -d
    return Solid([HalfSpaces(equations[:, :3], -equations[:, 3])], vertices, **kwargs)


def box(lo, hi, **kwargs):
    """Axis-aligned box between corners lo and hi."""
    lo, hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    solid = Solid([AxisAlignedSlabs(lo, hi)], corners, **kwargs)
    solid.base_mesh = lambda max_edge: _box_mesh(lo, hi, GRID_SPACING * max_edge)
    return solid


def _box_mesh(lo, hi, spacing):
    """Closed box mesh: a regular grid of cells no longer than spacing on each face."""
    counts = np.maximum(1, np.ceil((hi - lo) / spacing)).astype(int)
    ticks = [np.linspace(lo[a], hi[a], counts[a] + 1) for a in range(3)]
    vertices, faces, num_vertices = [], [], 0
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        grid_u, grid_v = np.meshgrid(ticks[u], ticks[v], indexing="ij")  # [n_u + 1, n_v + 1]
        for value in (lo[axis], hi[axis]):
            points = np.zeros(grid_u.shape + (3,))
            points[..., axis], points[..., u], points[..., v] = value, grid_u, grid_v
            index = num_vertices + np.arange(grid_u.size).reshape(grid_u.shape)
            a, b, c, d = index[:-1, :-1], index[1:, :-1], index[1:, 1:], index[:-1, 1:]
            faces += [np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)]
            vertices.append(points.reshape(-1, 3))
            num_vertices += grid_u.size
    vertices, inverse = np.unique(np.concatenate(vertices).round(9), axis=0, return_inverse=True)
    return _orient_outward(vertices, inverse.reshape(-1)[np.concatenate(faces)])


def _orient_outward(vertices, faces):
    """Flip triangles of a convex closed mesh so their normals point away from its centre."""
    corners = vertices[faces]  # [num_faces, 3, 3]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    inward = np.sum(normals * (corners.mean(axis=1) - vertices.mean(axis=0)), axis=1) < 0
    faces = faces.copy()
    faces[inward] = faces[inward][:, ::-1]
    return vertices, faces


def _z_slab(z0, z1):
    return HalfSpaces(np.array([[0.0, 0, 1], [0, 0, -1]]), np.array([z1, -z0]))


def cylinder(center_xy, radius, z0, z1, sections=48, **kwargs):
    """Vertical capped cylinder."""
    angles = np.linspace(0, 2 * np.pi, sections, endpoint=False)
    solid = _vertical_cylinder_solid(center_xy, radius, z0, z1, angles, [], **kwargs)
    solid.base_mesh = lambda max_edge: _cylinder_mesh(solid.hull_points[:sections], z0, z1, max_edge)
    return solid


def _cylinder_mesh(rim, z0, z1, max_edge):
    """Closed cylinder mesh: rings of the rim [sections, 3] every <= max_edge in z, fan caps."""
    sections = len(rim)
    levels = np.linspace(z0, z1, int(np.ceil((z1 - z0) / (GRID_SPACING * max_edge))) + 1)
    rings = np.concatenate([np.c_[rim[:, :2], np.full(sections, z)] for z in levels])  # [levels * sections, 3]
    centers = np.array([[*rim[:, :2].mean(axis=0), z0], [*rim[:, :2].mean(axis=0), z1]])
    vertices = np.concatenate([rings, centers])
    k = np.arange(sections)
    faces = []
    for level in range(len(levels) - 1):
        low, high = level * sections + k, (level + 1) * sections + k
        low_next, high_next = level * sections + (k + 1) % sections, (level + 1) * sections + (k + 1) % sections
        faces += [np.stack([low, low_next, high_next], 1), np.stack([low, high_next, high], 1)]
    top = (len(levels) - 1) * sections
    bottom_center, top_center = len(rings), len(rings) + 1
    faces += [np.stack([np.full(sections, bottom_center), (k + 1) % sections, k], 1),
              np.stack([np.full(sections, top_center), top + k, top + (k + 1) % sections], 1)]
    return _orient_outward(vertices, np.concatenate(faces))


def half_cylinder(center_xy, radius, z0, z1, facing_xy, sections=24, **kwargs):
    """Vertical cylinder cut in half by the plane through its axis; the kept half bulges along facing_xy."""
    facing = np.asarray(facing_xy, dtype=float) / np.linalg.norm(facing_xy)
    start = np.arctan2(facing[1], facing[0]) - np.pi / 2
    angles = start + np.linspace(0, np.pi, sections + 1)
    back = np.array([-facing[0], -facing[1], 0.0])
    cut = HalfSpaces(back[None], np.array([back[:2] @ np.asarray(center_xy, dtype=float)]))
    return _vertical_cylinder_solid(center_xy, radius, z0, z1, angles, [cut], **kwargs)


def _vertical_cylinder_solid(center_xy, radius, z0, z1, angles, extra_constraints, **kwargs):
    center_xy = np.asarray(center_xy, dtype=float)
    rim = center_xy + radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)  # [num_angles, 2]
    hull = np.concatenate([np.c_[rim, np.full(len(rim), z0)], np.c_[rim, np.full(len(rim), z1)]])
    constraints = [VerticalCylinder(center_xy, radius), _z_slab(z0, z1)] + extra_constraints
    return Solid(constraints, hull, **kwargs)


def sphere_cap(center, radius, z_min, rings=12, sections=48, **kwargs):
    """Part of a ball above the plane z = z_min (a hemisphere when z_min = center z)."""
    center = np.asarray(center, dtype=float)
    lowest = np.arcsin(np.clip((z_min - center[2]) / radius, -1, 1))
    elevations = np.linspace(lowest, np.pi / 2, rings + 1)[:, None]  # [rings + 1, 1]
    azimuths = np.linspace(0, 2 * np.pi, sections, endpoint=False)[None, :]
    directions = np.stack([np.cos(elevations) * np.cos(azimuths), np.cos(elevations) * np.sin(azimuths),
                           np.sin(elevations) + 0 * azimuths], axis=-1)  # [rings + 1, sections, 3]
    hull = center + radius * directions.reshape(-1, 3)
    floor = HalfSpaces(np.array([[0.0, 0, -1]]), np.array([-z_min]))
    return Solid([Ball(center, radius), floor], hull, **kwargs)


def pyramid(base_center, base_radius, height, sides, rotation=0.0, **kwargs):
    """Regular pyramid (a spire) standing on the plane z = base_center z."""
    angles = rotation + np.linspace(0, 2 * np.pi, sides, endpoint=False)
    base = np.asarray(base_center, dtype=float) + base_radius * np.stack(
        [np.cos(angles), np.sin(angles), np.zeros(sides)], axis=1
    )
    apex = np.asarray(base_center, dtype=float) + [0, 0, height]
    return polyhedron(np.vstack([base, apex]), **kwargs)


def gable_prism(x0, x1, y0, y1, z_eaves, z_ridge, ridge_along="x", **kwargs):
    """Triangular prism (a gabled roof or pediment) over the rectangle [x0, x1] x [y0, y1]."""
    if ridge_along == "x":
        ym = (y0 + y1) / 2
        section = [(y0, z_eaves), (y1, z_eaves), (ym, z_ridge)]
        vertices = [(x, y, z) for x in (x0, x1) for y, z in section]
    else:
        xm = (x0 + x1) / 2
        section = [(x0, z_eaves), (x1, z_eaves), (xm, z_ridge)]
        vertices = [(x, y, z) for y in (y0, y1) for x, z in section]
    return polyhedron(vertices, **kwargs)
