"""Pose matching of multi-piece rigged characters with the default `auto` rule (issue 13), on
the real data of ../shared/data (skipped when absent).

Soldier -> Michelle (tests/character_scenes.soldier_michelle: Michelle's dance-01, 12 frames,
retargeted onto Soldier by bone name; Soldier 54 pieces, Michelle 16, her hair 56 % of her
triangles), sampled by the add-on's sampler and matched as the pipeline does
(core.proxy.match_with_proxies). With the point-cloud Laplacian (auto's choice for
several pieces until the pieces operator) Michelle's frame 6 (118: her hands touch) was an
outlier of the conformal differences (norm 615 against frame 10) that aligned a wrong
matching below the Gaussian chance level (auto 6/12; 10/12 with the marginal gate,
core.selection.MARGINAL_GATE). auto now builds the pieces operator (core.laplacian: mesh
Laplacian per piece, point-cloud couplings across pieces only) and matches 12/12 (base
(6, 6); conformal still gated at 0.89 of its shuffled null, area 0.41 and extrinsic 0.59 of
the weight). Measured 2026-12-18: 122 s wall under load ~8."""
import numpy as np
import pytest

from blender_env import bpy, fresh_scene
from conftest import require_data

import character_scenes as cs  # noqa: E402


@pytest.fixture(scope="module")
def soldier_michelle_frames():
    """(A, B): Soldier's and Michelle's 12 sampled frames as core collections."""
    require_data("threejs_characters")
    from core.matching import collection_from_arrays
    from shapecoll_addon import sampling

    fresh_scene()
    pair = cs.soldier_michelle()
    frames = sampling.parse_frames(pair["frames"])
    sa = sampling.sample_character(bpy.context, pair["source"], "FRAMES", frames=frames)
    sb = sampling.sample_character(bpy.context, pair["target"], "FRAMES", frames=frames)
    A = collection_from_arrays(list(np.asarray(sa.positions, float)), sa.faces, name="soldier")
    B = collection_from_arrays(list(np.asarray(sb.positions, float)), sb.faces, name="michelle")
    return A, B


def test_soldier_michelle_frames_match_with_auto(soldier_michelle_frames):
    from core.laplacian import SpectralCache
    from core.proxy import match_with_proxies
    from core.settings import MethodSettings

    A, B = soldier_michelle_frames
    settings = MethodSettings()  # auto, seed 0: initial base pair (10, 7)
    r = match_with_proxies(A, B, settings, cache=SpectralCache(settings.laplacian), certify=False, lift=False)
    right = sum(a == b for a, b in r.matches)
    print(f"\nSoldier -> Michelle auto: {right}/12 frames matched to themselves, base {r.base_pair}, "
          f"history {r.base_history}; {r.inner_product_reason}")
    assert right == 12, r.matches
    assert r.inner_product == "extrinsic", r.inner_product_weights
    assert not r.selection_scores["extrinsic"].gated


def test_michelle_self_contact_leaves_the_pieces_operator_sane(soldier_michelle_frames):
    """At Michelle's frame 118 (shape 6) her hands touch (left index finger on right thumb:
    points of her body piece 0.001-0.002 apart there, ~0.11 apart at frame 10, unit area). The point-cloud
    Laplacian couples them, and her conformal shape difference against frame 10 has norm
    615 (1.8-14 for the other frames); the pieces operator ("auto") takes a piece's couplings
    from its triangles only: 1.3. Two operators and one eigenbasis per kind (~6 s of CPU)."""
    from core.collection import Collection
    from core.laplacian import SpectralCache
    from core.settings import MethodSettings
    from core.shape_difference import shape_differences

    _, B = soldier_michelle_frames
    two = Collection([B.shapes[0], B.shapes[6]], None, name="michelle 10, 118")
    norm = {}
    for kind in ("point_cloud", "auto"):
        cache = SpectralCache(kind)
        sd = shape_differences(two, 0, MethodSettings(laplacian=kind), cache)
        norm[kind] = float(np.linalg.norm(sd.conformal[1], 2))
        assert cache.operator(two.shapes[1]).n_components == 1
    print(f"\nMichelle |R(10 -> 118)|_2: point cloud {norm['point_cloud']:.1f}, auto (pieces) {norm['auto']:.2f}")
    assert norm["point_cloud"] > 100, norm
    assert norm["auto"] < 3, norm
