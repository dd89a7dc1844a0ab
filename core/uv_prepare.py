"""The UV write-back's work that needs no dense map, done ahead (no bpy).

    warm_up(source_vertices, source_faces, source_uvs, target_vertices, target_faces,
            rest=None) -> None

Carrying a texture (core.texture_map, core.uv_transfer.transfer_corner_uvs,
core.texture_quality; the add-on's uv.transfer_uvs) reads much that depends on the two
surfaces alone: the source's UV islands, its textureless triangles, its UV-continuous
neighbours, its welded pieces and normals, its triangles' normals and centroids, the KD-trees over its textured triangles, its own
UV stretch; the target welded and its robust Laplacian; the rest-pose baseline of the bone
agreement. Each of those functions keeps its answers by content (core.content_memo), so
calling them here once the surfaces are known (the dense map's base shapes: its base pair,
core.pipeline's on_base_pair) answers the calls after the dense map at once. Run it on a
thread beside the dense map (core.threads.in_background) and wait for it before the write-back:
the answers are the same, only earlier.
"""
from __future__ import annotations

import numpy as np

from .rig import rest_pose_nearest
from .surface_points import facing_triangles, triangle_index
from .texture_map import hidden_triangles, source_surface, welded_target
from .texture_quality import source_quality
from .uv_islands import chart_adjacency, uv_islands


def warm_up(source_vertices, source_faces, source_uvs, target_vertices, target_faces, rest=None) -> None:
    """Compute (and keep) the write-back's map-free answers for a source (n_A, 3) / (m_A, 3)
    with corner UVs (m_A, 3, 2) and a target (n_B, 3) / (m_B, 3), in the dense map's poses,
    as float64 / int64 arrays like transfer_uvs passes them; rest: (rest_A, rest_B) rest
    poses for the bone agreement's baseline (core.rig.rest_pose_nearest), or None."""
    if rest is not None and rest[0] is not None and rest[1] is not None:
        rest_pose_nearest(*rest)  # the report's, the first asked after the dense map
    sv = np.asarray(source_vertices, float)
    sf = np.asarray(source_faces, np.int64)
    suv = np.asarray(source_uvs, float)
    islands = uv_islands(sf, suv, sv)
    hidden = hidden_triangles(sv, sf, suv, islands)
    source_surface(sv, sf)
    facing_triangles(sv, sf)  # the texture map's facing projection
    chart_adjacency(sf, suv, sv)
    # the transfer's nearest triangles to the faces' mapped centroids: among the textured ones
    triangle_index(sv, sf, np.flatnonzero(~hidden) if hidden.any() else None).build_trees()
    source_quality(sv, sf, suv, islands)
    welded_target(target_vertices, target_faces)
