"""How well a texture survives a UV map carried onto a target mesh (issue 12, no bpy).

    texture_quality(target_vertices, target_faces, corner_uvs, source_vertices, source_faces,
                    source_corner_uvs, reference_triangles) -> dict
    triangle_texel_scales, stretched_faces: per-face checks (per corner against known UVs:
    core.uv_transfer.corner_uv_errors)

The target's UVs (m_B, 3, 2 per triangle corner, e.g. core.uv_transfer.transfer_corner_uvs's)
are judged against the source's own UV layout, which the texture was painted for:

- collapsed: the target triangle's UV area is below `collapse_ratio` of its fair share
  (its share of the target's 3-D area times the source's total UV area): the texture is
  smeared to a sliver on it;
- flipped: not collapsed, and the sign of its UV area (target winding) opposes the
  orientation of the source UV chart it reads from (the sign of its reference triangle's
  UV area, source winding; see chart_orientation): the texture is mirrored on it. Both
  meshes must be consistently wound (outward normals);
- stretch: L2 stretch (Sander et al.) relative to the texel density of the source island
  read (and core.metrics.uv_stretch, one scale for the atlas),
  beside the same measure of the source's own UVs for reference;
- stretched: share of target triangles whose stretch L2_t exceeds `STRETCHED` (torn: the
  face spans a jump of the map).
"""
from __future__ import annotations

import numpy as np

from .content_memo import Memo, digest
from .errors import MeshError
from .metrics import COLLAPSE_RATIO, uv_stretch

STRETCHED = 4.0  # a triangle whose L2 stretch exceeds this is torn across a jump of the map


def signed_uv_areas(corner_uvs: np.ndarray) -> np.ndarray:
    """(m,) signed UV area of each triangle (positive: counter-clockwise in UV)."""
    uv = np.asarray(corner_uvs, float)
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def island_orientation(islands: np.ndarray, signed_areas: np.ndarray) -> np.ndarray:
    """(n_islands,) +1 / -1: the sign of each island's summed signed UV area (0 -> +1)."""
    tot = np.bincount(np.asarray(islands, np.int64), np.asarray(signed_areas, float))
    return np.where(tot < 0, -1.0, 1.0)


def chart_orientation(source_corner_uvs: np.ndarray, islands: np.ndarray) -> np.ndarray:
    """(m,) +1 / -1 per source triangle: the orientation of the UV chart there, its own signed
    UV area's sign (an island can hold mirrored halves: game atlases lay the left and right
    sides over one another, joined at the centre line), the island's where it is degenerate."""
    a = signed_uv_areas(source_corner_uvs)
    own = np.sign(a)
    isl = np.asarray(islands, np.int64)
    return np.where(np.abs(a) > 1e-14, own, island_orientation(isl, a)[isl])


def _stretch_sq(v, f, uv) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per triangle: ((Gamma^2 + gamma^2) / 2 of the map UV -> surface (inf where the UV area
    is 0), |UV area|, 3-D area)."""
    q = v[f]
    s, t = uv[..., 0], uv[..., 1]
    a_uv = np.abs(signed_uv_areas(uv))
    a3 = 0.5 * np.linalg.norm(np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]), axis=1)
    ns = q[:, 0] * (t[:, 1] - t[:, 2])[:, None] + q[:, 1] * (t[:, 2] - t[:, 0])[:, None] + q[:, 2] * (t[:, 0] - t[:, 1])[:, None]
    nt = q[:, 0] * (s[:, 2] - s[:, 1])[:, None] + q[:, 1] * (s[:, 0] - s[:, 2])[:, None] + q[:, 2] * (s[:, 1] - s[:, 0])[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        l2sq = (np.sum(ns ** 2, 1) + np.sum(nt ** 2, 1)) / (8.0 * a_uv ** 2)
    return np.where(a_uv > 0, l2sq, np.inf), a_uv, a3


def island_densities(source_vertices, source_faces, source_corner_uvs, islands) -> np.ndarray:
    """(n_islands,) texel density of each source UV island: its UV area / its 3-D area."""
    _, a_uv, a3 = _stretch_sq(np.asarray(source_vertices, float), np.asarray(source_faces, np.int64),
                              np.asarray(source_corner_uvs, float))
    return _densities(np.asarray(islands, np.int64), a_uv, a3)


def _densities(isl, a_uv, a3) -> np.ndarray:
    """(n_islands,) UV area / 3-D area per island of the triangles' areas (island_densities)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.bincount(isl, a_uv) / np.bincount(isl, a3)
    return np.where(np.isfinite(d), d, 0.0)


def _island_stretch(v, f, uv, density, area_ratio, collapse_ratio, stretch_sq=None):
    """(collapsed (m,) bool, L2_t (m,), 3-D areas (m,)): each triangle's L2 stretch relative to
    the texel density `density` (m,) its island is painted at, 3-D areas times `area_ratio`;
    stretch_sq: _stretch_sq(v, f, uv) when the caller has it."""
    l2sq, a_uv, a3 = _stretch_sq(v, f, uv) if stretch_sq is None else stretch_sq
    fair = a3 * area_ratio * density
    collapsed = (a3 > 0) & (a_uv < collapse_ratio * fair)
    with np.errstate(invalid="ignore"):
        l2 = np.sqrt(l2sq * area_ratio * density)
    return collapsed, l2, a3


def _median_l2(l2, a3, ok) -> tuple[float, float]:
    if not ok.any():
        return float("inf"), float("inf")
    return float(np.median(l2[ok])), float(np.sqrt(np.sum(a3[ok] * l2[ok] ** 2) / a3[ok].sum()))


def texture_quality(target_vertices, target_faces, corner_uvs, source_vertices, source_faces, source_corner_uvs,
                    reference_triangles, *, source_islands=None, collapse_ratio: float = COLLAPSE_RATIO,
                    hidden=None) -> dict:
    """Collapsed / flipped / stretched shares and UV stretch of UVs carried onto a target.

    target_vertices (n_B, 3), target_faces (m_B, 3), corner_uvs (m_B, 3, 2): the target and
    its carried UVs; source_vertices (n_A, 3), source_faces (m_A, 3), source_corner_uvs
    (m_A, 3, 2): the source and its own UVs; reference_triangles (m_B,): the source triangle
    each target triangle reads its UVs from (TransferResult.face_triangles, per target
    polygon, taken at each triangle's polygon). source_islands: (m_A,) core.uv_transfer.
    uv_islands (computed when None); hidden: (m_A,) core.texture_map.hidden_triangles of the
    source with those islands (computed when None). Shares are of the target triangles with
    3-D area.

    Stretch is measured two ways. "stretch_median" / "stretch_l2": core.metrics.uv_stretch
    (one scale for the whole atlas). "island_stretch_median" / "island_stretch_l2": each
    triangle's L2 relative to the texel density of the source island it reads (UV area / 3-D
    area of the island; the target's area scaled to the source's): 1 where the texture keeps
    the size it was painted at, whatever the atlas packs small or large (game characters'
    atlases do). "collapsed" uses the same island density for the fair UV area. The
    source's own UVs are measured the same way ("source_..." keys) for reference.

    Returns {"collapsed", "flipped", "collapsed_area", "flipped_area" (the same as shares of
    the target's area), "stretched", "island_stretch_median", "island_stretch_l2",
    "stretch_median", "stretch_l2", "source_island_stretch_median", "source_island_stretch_l2",
    "source_stretch_median", "source_stretch_l2", "n_triangles", "hidden" (share reading a source
    triangle that carries no texture, core.texture_map.hidden_triangles: its UV island is a
    speck of the atlas; such a triangle reads one colour and is not counted collapsed)}.
    """
    from .texture_map import hidden_triangles
    from .uv_islands import uv_islands

    v = np.asarray(target_vertices, float)
    f = np.asarray(target_faces, np.int64)
    uv = np.asarray(corner_uvs, float)
    sv = np.asarray(source_vertices, float)
    sf = np.asarray(source_faces, np.int64)
    suv = np.asarray(source_corner_uvs, float)
    ref = np.asarray(reference_triangles, np.int64).ravel()
    if uv.shape != (len(f), 3, 2) or suv.shape != (len(sf), 3, 2):
        raise MeshError(f"texture_quality: corner UVs must be ({len(f)}, 3, 2) and ({len(sf)}, 3, 2), "
                        f"got {uv.shape} and {suv.shape}")
    if ref.shape != (len(f),) or (len(ref) and (ref.min() < 0 or ref.max() >= len(sf))):
        raise MeshError(f"texture_quality: reference_triangles must be ({len(f)},) source triangle indices")
    isl = uv_islands(sf, suv, sv) if source_islands is None else np.asarray(source_islands, np.int64)
    src = source_quality(sv, sf, suv, isl, collapse_ratio)
    dens, a3_src = src["densities"], src["areas"]
    tgt_sq = _stretch_sq(v, f, uv)
    a3_tgt = tgt_sq[2]
    ratio = a3_src.sum() / max(a3_tgt.sum(), 1e-300)
    collapsed, l2, a3 = _island_stretch(v, f, uv, dens[isl[ref]], ratio, collapse_ratio, tgt_sq)
    has = a3 > 0
    n = max(int(has.sum()), 1)
    orient = src["orientation"][ref]
    flipped = has & ~collapsed & (signed_uv_areas(uv) * orient < 0)
    stretched = has & ~collapsed & (l2 > STRETCHED)
    med, l2n = _median_l2(l2, a3, has & ~collapsed)
    s_med, s_l2n, ss = src["island_stretch_median"], src["island_stretch_l2"], src["stretch"]
    hid = hidden_triangles(sv, sf, suv, isl) if hidden is None else np.asarray(hidden, bool).ravel()
    st = uv_stretch(v, f, uv, collapse_ratio)
    tot = max(float(a3[has].sum()), 1e-300)
    return {"collapsed": float(collapsed.sum() / n), "flipped": float(flipped.sum() / n),
            "collapsed_area": float(a3[collapsed].sum() / tot), "flipped_area": float(a3[flipped].sum() / tot),
            "stretched": float(stretched.sum() / n), "island_stretch_median": med, "island_stretch_l2": l2n,
            "stretch_median": st["median"], "stretch_l2": st["l2"],
            "source_island_stretch_median": s_med, "source_island_stretch_l2": s_l2n,
            "source_stretch_median": ss["median"], "source_stretch_l2": ss["l2"], "n_triangles": int(has.sum()),
            "hidden": float((has & hid[ref]).sum() / n)}


_SOURCES = Memo(2)  # source_quality answers, by content (core.uv_prepare asks ahead)


def source_quality(source_vertices, source_faces, source_corner_uvs, islands,
                   collapse_ratio: float = COLLAPSE_RATIO) -> dict:
    """What texture_quality measures of the source's own UVs (islands (m_A,): their
    uv_islands): {"densities" (n_islands,) island texel densities, "areas" (m_A,) 3-D areas,
    "orientation" (m_A,) chart_orientation, "island_stretch_median", "island_stretch_l2",
    "stretch" (core.metrics.uv_stretch of the source)}. Kept by content (read-only arrays)."""
    sv = np.asarray(source_vertices, float)
    sf = np.asarray(source_faces, np.int64)
    suv = np.asarray(source_corner_uvs, float)
    isl = np.asarray(islands, np.int64)

    def measure():
        src_sq = _stretch_sq(sv, sf, suv)  # read three times below
        dens = _densities(isl, src_sq[1], src_sq[2])  # island_densities
        s_col, s_l2, s_a3 = _island_stretch(sv, sf, suv, dens[isl], 1.0, collapse_ratio, src_sq)
        s_med, s_l2n = _median_l2(s_l2, s_a3, (s_a3 > 0) & ~s_col)
        out = {"densities": dens, "areas": src_sq[2], "orientation": chart_orientation(suv, isl),
               "island_stretch_median": s_med, "island_stretch_l2": s_l2n,
               "stretch": uv_stretch(sv, sf, suv, collapse_ratio)}
        for k in ("densities", "areas", "orientation"):
            out[k].setflags(write=False)
        return out

    return _SOURCES.get(digest("quality", sv, sf, suv, isl, float(collapse_ratio)), measure)


def triangle_texel_scales(vertices: np.ndarray, faces: np.ndarray, corner_uvs: np.ndarray) -> np.ndarray:
    """(m,) UV perimeter / 3D perimeter of each triangle: UV units per unit length, locally."""
    v = np.asarray(vertices, float)[np.asarray(faces, np.int64)]
    uv = np.asarray(corner_uvs, float)
    p3 = sum(np.linalg.norm(v[:, (i + 1) % 3] - v[:, i], axis=1) for i in range(3))
    p2 = sum(np.linalg.norm(uv[:, (i + 1) % 3] - uv[:, i], axis=1) for i in range(3))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(p3 > 0, p2 / p3, 0.0)


def stretched_faces(loop_uvs: np.ndarray, loop_starts: np.ndarray, loop_points: np.ndarray,
                    loop_scale: np.ndarray, factor: float = 4.0) -> np.ndarray:
    """(n_faces,) bool: target faces stretched across the texture atlas.

    A face is stretched when its UV perimeter exceeds `factor` times its mapped 3D perimeter
    times the largest texel scale among its corners' source triangles (loop_scale (n_loops,),
    e.g. triangle_texel_scales(...)[result.loop_triangles]). Inside one chart the UV map is
    piecewise affine, so a seam-free face stays near ratio 1; a face across a seam spans the
    gap between two charts. loop_points (n_loops, 3): the corners' mapped points on A.
    This check is independent of how seams were resolved."""
    uv = np.asarray(loop_uvs, float)
    pts = np.asarray(loop_points, float)
    starts = np.asarray(loop_starts, np.int64)
    n_loops = len(uv)
    ends = np.append(starts[1:], n_loops)
    nxt = np.arange(1, n_loops + 1)
    nxt[ends - 1] = starts
    face_of_loop = np.repeat(np.arange(len(starts)), ends - starts)
    per_uv = np.bincount(face_of_loop, np.linalg.norm(uv[nxt] - uv, axis=1), minlength=len(starts))
    per_3d = np.bincount(face_of_loop, np.linalg.norm(pts[nxt] - pts, axis=1), minlength=len(starts))
    scale = np.zeros(len(starts))
    np.maximum.at(scale, face_of_loop, np.broadcast_to(np.asarray(loop_scale, float), (n_loops,)))
    return per_uv > factor * scale * per_3d + 1e-9
