"""The embedded face pair: two ICT FaceKit identities with the same ARKit-named expression
shape keys, built from the committed subset data/ict_faces.npz (load_ict_subset)."""
from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from .bpy_helpers import _plain_material, _use_nodes, _use_scene

DATA_DIR = Path(__file__).resolve().parent / "data"

ICT_NPZ = DATA_DIR / "ict_faces.npz"
# identity weights of the two faces (the same as tests/ict.py uses for the core's tests)
FACE_IDENTITIES = {"SourceFace": {0: 2.5}, "TargetFace": {0: -2.5, 1: 2.0}}
FACE_SEED = 0
FACE_SCALE = 0.01  # ICT units are centimetres


def load_ict_subset(path=ICT_NPZ) -> dict:
    """The committed ICT FaceKit subset (see demo/make_ict_subset.py) as float64/int64 arrays,
    with "polygons": list of vertex-index lists and "poly_uv": (corners, 2) UV per corner."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the ICT FaceKit subset is missing (run demo/make_ict_subset.py)")
    d = np.load(path)
    sizes = d["poly_sizes"].astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    pv = d["poly_vertices"].astype(np.int64)
    return {
        "neutral": d["neutral"].astype(np.float64),
        "identity_deltas": d["identity_deltas"].astype(np.float64),
        "expression_names": [str(x) for x in d["expression_names"]],
        "expression_deltas": d["expression_deltas"].astype(np.float64),
        "poly_sizes": sizes, "poly_starts": starts, "poly_vertices": pv,
        "poly_uv": d["uvs"].astype(np.float64)[d["poly_uvs"]],
    }


def _to_blender(v: np.ndarray) -> np.ndarray:
    """ICT (Y up, +Z forward, cm) -> Blender (Z up, -Y forward, m)."""
    return np.column_stack([v[:, 0], -v[:, 2], v[:, 1]]) * FACE_SCALE


def _face_mesh(name: str, basis: np.ndarray, sizes, starts, pv) -> bpy.types.Mesh:
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(basis))
    me.vertices.foreach_set("co", basis.ravel())
    me.loops.add(len(pv))
    me.loops.foreach_set("vertex_index", pv)
    me.polygons.add(len(sizes))
    me.polygons.foreach_set("loop_start", starts)
    me.update(calc_edges=True)
    me.validate(verbose=False)
    return me


def _uv_texture(size: int = 1024) -> np.ndarray:
    """(size, size, 4) float32: hue varies with u, brightness with v, an 8x8 checker and a
    dark grid every 1/16, so a transferred UV map shows its layout and any stretching."""
    u = (np.arange(size) + 0.5) / size
    U, V = np.meshgrid(u, u)  # rows are v
    hue = U
    rgb = np.zeros((size, size, 3))
    # vectorised HSV -> RGB
    h6 = hue * 6.0
    i = np.floor(h6).astype(int) % 6
    f = h6 - np.floor(h6)
    val = 0.55 + 0.45 * V
    sat = np.full_like(U, 0.8)
    p, q, t = val * (1 - sat), val * (1 - sat * f), val * (1 - sat * (1 - f))
    table = [(val, t, p), (q, val, p), (p, val, t), (p, q, val), (t, p, val), (val, p, q)]
    for k, (r, g, b) in enumerate(table):
        m = i == k
        rgb[m] = np.stack([r[m], g[m], b[m]], 1)
    checker = (np.floor(U * 8) + np.floor(V * 8)) % 2
    rgb *= np.where(checker == 1, 1.0, 0.7)[..., None]
    grid = (np.abs((U * 16) - np.round(U * 16)) < 0.04) | (np.abs((V * 16) - np.round(V * 16)) < 0.04)
    rgb[grid] *= 0.25
    return np.concatenate([rgb, np.ones((size, size, 1))], axis=2).astype(np.float32)


def build_face_pair(n_expressions: int = 20, scene=None, seed: int = FACE_SEED, texture_size: int = 1024) -> dict:
    """Build "SourceFace" and "TargetFace": two ICT FaceKit identities (face region, 9409
    vertices, quads and triangles as in ICT's OBJ) with a "Basis" key and the same
    `n_expressions` ARKit-named expression keys (value 0). The source has ICT's UV map
    "UVMap" and a packed generated texture; the target has no UV map, a plain material and
    its vertex order shuffled with `seed`.

    Returns {"source", "target": objects, "target_to_source_vertex": (n,) int64, the
    source vertex for each target vertex (ground truth), "keys": expression key names}.
    """
    scene = _use_scene(scene)
    d = load_ict_subset()
    names = d["expression_names"]
    if not 2 <= n_expressions <= len(names):
        raise ValueError(f"n_expressions must be in [2, {len(names)}], got {n_expressions}")
    names = names[:n_expressions]
    sizes, starts, pv = d["poly_sizes"], d["poly_starts"], d["poly_vertices"]
    n = len(d["neutral"])
    perm = np.random.default_rng(seed).permutation(n)  # target vertex j = source vertex perm[j]
    inv = np.empty_like(perm)
    inv[perm] = np.arange(n)
    out = {}
    for side, x in (("SourceFace", -0.15), ("TargetFace", 0.15)):
        ident = d["neutral"].copy()
        for i, w in FACE_IDENTITIES[side].items():
            ident += w * d["identity_deltas"][i]
        order = perm if side == "TargetFace" else np.arange(n)
        corners = inv[pv] if side == "TargetFace" else pv
        me = _face_mesh(side, _to_blender(ident)[order], sizes, starts, corners)
        obj = bpy.data.objects.new(side, me)
        scene.collection.objects.link(obj)
        obj.location = (x, 0, 0)
        obj.shape_key_add(name="Basis", from_mix=False)
        for k, name in enumerate(names):
            key = obj.shape_key_add(name=name, from_mix=False)
            key.data.foreach_set("co", _to_blender(ident + d["expression_deltas"][k])[order].ravel())
            key.value = 0.0
        if side == "SourceFace":
            uv = me.uv_layers.new(name="UVMap")
            uv.data.foreach_set("uv", d["poly_uv"].ravel())
            img = bpy.data.images.new("SourceFace_texture", texture_size, texture_size, alpha=False)
            img.pixels.foreach_set(_uv_texture(texture_size).ravel())
            img.pack()
            mat = bpy.data.materials.new("SourceFace_textured")
            _use_nodes(mat)
            nt = mat.node_tree
            bsdf = next(nd for nd in nt.nodes if nd.type == "BSDF_PRINCIPLED")
            tex = nt.nodes.new("ShaderNodeTexImage")  # the active render UV map
            tex.image = img
            nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
            me.materials.append(mat)
        else:
            _plain_material(obj, "TargetFace_plain", (0.8, 0.7, 0.62))
        for p in me.polygons:
            p.use_smooth = True
        out[side] = obj
    return {"source": out["SourceFace"], "target": out["TargetFace"],
            "target_to_source_vertex": perm.astype(np.int64), "keys": list(names)}
