"""The source body's UV map and generated texture: the colour of each rest-pose surface point
(surface_colours: body part, 3D checker, front cues) baked into an image on its UV islands
(bake_texture), and the textured material that shows it."""
from __future__ import annotations

import math

import bpy
import numpy as np

from .body_build import skin_weights
from .body_specs import BONE_NAMES, BodySpec
from .bpy_helpers import _make_active, _use_nodes

def _unwrap(obj, method: str) -> None:
    """UV map "UVMap" on obj: Blender's smart UV project ("smart") or a cube projection ("cube")."""
    me = obj.data
    if "UVMap" not in me.uv_layers:
        me.uv_layers.new(name="UVMap")
    _make_active(obj)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.mesh.select_all(action="SELECT")
    if method == "smart":
        bpy.ops.uv.smart_project(angle_limit=math.radians(66), island_margin=0.01, area_weight=0.0,
                                 correct_aspect=True, scale_to_bounds=False)
    else:
        bpy.ops.uv.cube_project(cube_size=0.6, correct_aspect=True, scale_to_bounds=True)
    bpy.ops.object.mode_set(mode="OBJECT")


_PART_COLOURS = {  # a colour per body part; left and right differ so a mirrored map shows
    "head": (1.0, 0.85, 0.2), "neck": (1.0, 0.85, 0.2), "chest": (0.9, 0.25, 0.2),
    "spine": (0.95, 0.5, 0.15), "hips": (0.55, 0.3, 0.75),
    "upper_arm.L": (0.15, 0.35, 0.95), "forearm.L": (0.3, 0.65, 1.0),
    "upper_arm.R": (0.1, 0.75, 0.3), "forearm.R": (0.55, 0.95, 0.35),
    "thigh.L": (0.1, 0.75, 0.8), "shin.L": (0.55, 0.95, 0.95), "foot.L": (0.05, 0.3, 0.35),
    "thigh.R": (0.95, 0.3, 0.65), "shin.R": (1.0, 0.65, 0.85), "foot.R": (0.4, 0.05, 0.25),
}


def surface_colours(spec: BodySpec, points: np.ndarray, part: np.ndarray | None = None) -> np.ndarray:
    """(n, 3) RGB in [0, 1] of rest-pose surface points: the colour of the body part
    (`part`: (n,) index in BONE_NAMES, default the nearest part), a 3D checker of 8 cm
    cells, dark eyes and a white belly stripe (front cues)."""
    if part is None:
        part = np.argmax(skin_weights(spec, points, power=16.0, top=1), axis=1)
    col = np.array([_PART_COLOURS[b] for b in BONE_NAMES])[part]
    cell = np.floor(points / 0.08).astype(np.int64).sum(1) % 2
    col = col * np.where(cell == 1, 1.0, 0.62)[:, None]
    P = {k: np.array(v, float) for k, v in spec.joints.items()}
    hz = (P["head"] + P["top"]) / 2
    r = spec.bones["head"][2]
    for sx in (1, -1):
        eye = hz + [sx * r * 0.4, -r * 0.85, r * 0.2]
        col[np.linalg.norm(points - eye, axis=1) < r * 0.25] = (0.05, 0.05, 0.1)
    front = (points[:, 1] < P["spine"][1] - 0.5 * spec.bones["spine"][2]) & \
            (np.abs(points[:, 0]) < 0.3 * spec.bones["spine"][2]) & \
            (points[:, 2] > P["pelvis"][2]) & (points[:, 2] < P["neck"][2])
    col[front] = (1.0, 1.0, 1.0)
    return col


def bake_texture(obj, spec: BodySpec, size: int = 1024, uv_name: str = "UVMap") -> np.ndarray:
    """(size, size, 4) float32 RGBA image: each texel of obj's UV islands gets the
    surface_colours of the 3D point it covers (rasterized in UV space, body part of the
    nearest corner); texels outside the islands take their nearest island texel (no dark
    bleeding at seams)."""
    from scipy.ndimage import distance_transform_edt

    me = obj.data
    me.calc_loop_triangles()
    nt = len(me.loop_triangles)
    tri_loops = np.empty(nt * 3, np.int64)
    me.loop_triangles.foreach_get("loops", tri_loops)
    tri_verts = np.empty(nt * 3, np.int64)
    me.loop_triangles.foreach_get("vertices", tri_verts)
    tri_verts = tri_verts.reshape(nt, 3)
    uv = np.empty(len(me.loops) * 2)
    me.uv_layers[uv_name].data.foreach_get("uv", uv)
    uv = uv.reshape(-1, 2)[tri_loops].reshape(nt, 3, 2) * size - 0.5
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    vpart = np.argmax(skin_weights(spec, co, power=16.0, top=1), axis=1)
    tri_of = -np.ones((size, size), np.int64)
    bary_of = np.zeros((size, size, 3))
    lo_all = np.maximum(np.floor(uv.min(1)).astype(int), 0)
    hi_all = np.minimum(np.ceil(uv.max(1)).astype(int), size - 1)
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    for t in np.flatnonzero((np.abs(det) > 1e-12) & (hi_all >= lo_all).all(1)):
        lo, hi = lo_all[t], hi_all[t]
        xs, ys = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
        xs, ys = xs.ravel(), ys.ravel()
        dx, dy = xs - uv[t, 0, 0], ys - uv[t, 0, 1]
        l1 = (dx * e2[t, 1] - dy * e2[t, 0]) / det[t]
        l2 = (dy * e1[t, 0] - dx * e1[t, 1]) / det[t]
        inside = (l1 >= -1e-3) & (l2 >= -1e-3) & (l1 + l2 <= 1 + 1e-3)
        px, py = xs[inside], ys[inside]
        tri_of[py, px] = t
        bary_of[py, px] = np.column_stack([1 - l1[inside] - l2[inside], l1[inside], l2[inside]])
    hit = tri_of >= 0
    _, (iy, ix) = distance_transform_edt(~hit, return_indices=True)
    tri, bary = tri_of[iy, ix].ravel(), bary_of[iy, ix].reshape(-1, 3)
    pos = np.einsum("nk,nkd->nd", bary, co[tri_verts[tri]])
    part = vpart[tri_verts[tri, np.argmax(bary, axis=1)]]
    rgb = surface_colours(spec, pos, part).reshape(size, size, 3)
    rgba = np.concatenate([rgb, np.ones((size, size, 1))], axis=2)
    return rgba.astype(np.float32)


def _textured_material(obj, spec: BodySpec, size: int) -> bpy.types.Material:
    img = bpy.data.images.new(f"{spec.name}_texture", size, size, alpha=False)
    img.pixels.foreach_set(bake_texture(obj, spec, size).ravel())
    img.pack()
    mat = bpy.data.materials.new(f"{spec.name}_textured")
    _use_nodes(mat)
    nt = mat.node_tree
    bsdf = next(n for n in nt.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Roughness"].default_value = 0.7
    tex = nt.nodes.new("ShaderNodeTexImage")  # no UV node: the mesh's active render UV map
    tex.image = img
    tex.interpolation = "Closest"
    nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    obj.data.materials.append(mat)
    return mat
