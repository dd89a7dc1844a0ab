"""Pose matching of multi-piece rigged characters with the default `auto` rule (issue 13), on
the real data of ../shared/data (skipped when absent).

Soldier -> Michelle (tests/character_scenes.soldier_michelle: Michelle's dance-01, 12 frames,
retargeted onto Soldier by bone name; Soldier 54 pieces, Michelle 16, her hair 56 % of her
triangles), sampled by the add-on's sampler and matched as the pipeline does
(core.proxy.match_with_proxies). The conformal differences of these point-cloud Laplacians
are dominated by one outlying frame (Michelle's frame 6) and align a wrong matching well
below the Gaussian chance level (auto 6/12 before the marginal gate); against Q with each
axis shuffled (core.selection.MARGINAL_GATE) they sit at 0.88-1.00 of chance, get no say, and
the extrinsic operator leads (10/12; extrinsic alone 10/12, frames 2 and 5 swapped:
extrinsically close poses). Measured 2026-12-18: ~17 s of CPU, 50-90 s wall under load ~10."""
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
    assert right >= 10, r.matches
    w = r.inner_product_weights
    assert r.inner_product == "extrinsic" and w["conformal"] == 0.0, w
    # conformal's fit is what its outlier gives: gated (score 0.37-0.6 against the Gaussian null)
    sc = r.selection_scores["conformal"]
    assert sc.gated and sc.alignment_error >= 0.85 * sc.shuffled_null_error, sc
    assert not r.selection_scores["extrinsic"].gated
