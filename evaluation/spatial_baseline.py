"""Spatial (extrinsic) baselines without Blender: the frame the Blender user works in, and
ZoomOut started from a spatial map (issue #7, "what a Blender user does today").

- unit_area_centred(mesh): the mesh translated so its area-weighted centroid is at the
  origin and scaled to total area 1 (what the user does by hand before a Data Transfer).
- turned(mesh, degrees): rotated about the data's vertical axis (+Y: the Sumner cat/lion
  and the ICT faces are both Y-up) through the origin.
- closest_point_map(A, B): every vertex of B sent to the closest point of A's surface (3-D,
  exact): the map Blender's Data Transfer "Nearest Face Interpolated" computes, in numpy
  (used to cross-check the Blender read-back and where bpy is absent).
- zoomout_from_map(...): ZoomOut [Melzi et al. 2019] (core.intermap.zoomout, which reads
  the map as ZoomOut's reference code and pyFM do: nearest row of Phi_A C^T to each row of
  Phi_B) started from the functional map a point map induces at a small basis size.
All maps go from B's vertices to points on A (PointMap: triangle of A + barycentric).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import datasets  # noqa: F401  (puts the checkout on sys.path for `core`)
from core import intermap  # noqa: E402
from core.laplacian import SpectralCache  # noqa: E402
from core.mesh import Mesh  # noqa: E402
from core.pointmap import (PointMap, induced_functional_map, nearest_corner, precise_map,  # noqa: E402
                           used_vertices, vertex_mass, vertices_as_points)

VERTICAL_AXIS = 1  # +Y is up in both data sets

# ZoomOut from a spatial map: the induced C at ZOOMOUT_START functions, grown by
# ZOOMOUT_STEP to ZOOMOUT_END (the method's k1 = 50 is the end size of our own ZoomOut too)
ZOOMOUT_START = 20
ZOOMOUT_END = 50
ZOOMOUT_STEP = 5


def area_centroid(mesh: Mesh) -> np.ndarray:
    """(3,) area-weighted centroid of the surface (mean of triangle centroids by area)."""
    a = mesh.face_areas()
    c = mesh.vertices[mesh.faces].mean(axis=1)
    return (a[:, None] * c).sum(0) / a.sum()


def unit_area_centred(mesh: Mesh) -> Mesh:
    """The mesh with its area centroid at the origin and total area 1 (same faces)."""
    v = (mesh.vertices - area_centroid(mesh)) / np.sqrt(mesh.total_area())
    return Mesh(v, mesh.faces, name=mesh.name, uvs=mesh.uvs)


def rotation_about_vertical(degrees: float) -> np.ndarray:
    """(3, 3) rotation by `degrees` about the +Y axis (right-handed)."""
    t = np.radians(degrees)
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def turned(mesh: Mesh, degrees: float, centre: np.ndarray | None = None) -> Mesh:
    """The mesh rotated by `degrees` about the vertical axis through `centre` (default:
    its area centroid), so turning does not also move it."""
    if degrees == 0:
        return mesh
    c = area_centroid(mesh) if centre is None else np.asarray(centre, float)
    R = rotation_about_vertical(degrees)
    return Mesh((mesh.vertices - c) @ R.T + c, mesh.faces, name=f"{mesh.name} turned {degrees:g}", uvs=mesh.uvs)


def points_to_pointmap(mesh_A: Mesh, points: np.ndarray, source_index: int = 0, target_index: int = 0) -> PointMap:
    """A PointMap for points (n_B, 3) given in A's frame: each projected on the closest
    point of A's surface (exact; points that already lie on A keep their position)."""
    tri, bc = precise_map(mesh_A, mesh_A.vertices, np.asarray(points, float))
    return PointMap(tri, bc, nearest_corner(mesh_A, tri, bc), source_index, target_index)


def closest_point_map(mesh_A: Mesh, mesh_B: Mesh, source_index: int = 0, target_index: int = 0) -> PointMap:
    """Every vertex of B sent to the closest point of A's surface (both in one frame)."""
    return points_to_pointmap(mesh_A, mesh_B.vertices, source_index, target_index)


@dataclass
class ZoomOutResult:
    pointmap: PointMap
    C: np.ndarray  # (k_end, k_end): A functions -> B functions
    k_start: int
    k_end: int


def zoomout_from_map(mesh_A: Mesh, mesh_B: Mesh, pm: PointMap, *, cache: SpectralCache | None = None,
                     k_start: int = ZOOMOUT_START, k_end: int = ZOOMOUT_END, step: int = ZOOMOUT_STEP,
                     source_index: int = 0, target_index: int = 0) -> ZoomOutResult:
    """ZoomOut (core.intermap.zoomout) from the functional map C0 = Phi_B^T S_B P Phi_A
    (k_start x k_start) that the point map pm (B -> A) induces, up to k_end functions; the
    result is ZoomOut's last nearest-neighbour map (a vertex of A per vertex of B).
    Bases: core.laplacian's (the method's own Laplacian), via `cache`."""
    cache = cache or SpectralCache()
    bA, bB = cache.basis(mesh_A, k_end), cache.basis(mesh_B, k_end)
    phiA, phiB = bA.on_vertices()[:, :k_end], bB.on_vertices()[:, :k_end]
    massB = vertex_mass(bB)
    C0 = induced_functional_map(pm, mesh_A.faces, phiA[:, :k_start], phiB[:, :k_start], massB)
    C, T = intermap.zoomout(C0, phiA, phiB, massB, k_end, step, candidates_A=used_vertices(mesh_A))
    tri, bc = vertices_as_points(T, mesh_A.faces, mesh_A.n_vertices)
    return ZoomOutResult(PointMap(tri, bc, T, source_index, target_index), C, k_start, k_end)
