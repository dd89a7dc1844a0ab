"""core.pipeline: the one typed seam between the add-on (panel, batch, demo) and the core."""
import copy
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core import pipeline  # noqa: E402
from core.correspondence import CorrespondenceResult  # noqa: E402
from core.matching import MatchResult  # noqa: E402
from core.pointmap import PointMap  # noqa: E402
from core.settings import MethodSettings, SettingsError  # noqa: E402
from test_correspondence import isometric_pair  # noqa: E402


@pytest.fixture(scope="module")
def collection_run():
    A, B, perm = isometric_pair(n_shapes=5, level=3)
    stages = []
    res = pipeline.run_pipeline(A, B, MethodSettings(k1=30), progress=lambda stage, f: stages.append((stage, f)))
    res.reported_stages = stages  # (stage, fraction) as the core reported them
    return A, B, perm, res


def test_collection_mode_returns_the_core_dataclasses(collection_run):
    A, B, perm, res = collection_run
    assert res.mode == "collection" and res.two_shape is None
    assert isinstance(res.match, MatchResult) and isinstance(res.correspondence, CorrespondenceResult)
    assert isinstance(res.base_map, PointMap) and res.base_map is res.correspondence.maps[0]
    assert sorted(res.match.matches) == [(i, i) for i in range(5)]
    # the isometric copy: the map lands on the right vertex almost everywhere
    assert np.mean(res.base_map.vertex == perm) > 0.9
    j = res.to_json()
    assert j["mode"] == "collection" and j["match"]["matches"] == [[i, i] for i in range(5)]
    assert set(pipeline.STAGES) <= set(j["timings_s"])


def test_every_stage_is_timed(collection_run):
    *_, res = collection_run
    t = res.timings_s
    assert set(pipeline.STAGES) <= set(t), set(pipeline.STAGES) - set(t)
    assert all(v >= 0 for v in t.values())
    assert t["eigenbases"] > 0 and t["pointmap"] > 0 and t["alignment"] > 0


def test_stages_do_not_overlap(collection_run):
    *_, res = collection_run
    t = res.timings_s
    parts = sum(t[k] for k in pipeline.STAGES)
    assert parts <= t["total"] * 1.05 + 0.05  # the stages are parts of the run, not more than it


def test_the_dense_map_reports_the_stages_the_batch_waits_for(collection_run):
    """The batch starts the UV write-back's map-free work and the samples' packing at the first
    progress report of a core.progress.MAP_STAGES stage: a renamed stage would silently turn
    both off (only slower), so the names are read from core.progress and checked here."""
    from core import progress

    *_, res = collection_run
    seen = [s for s, _ in res.reported_stages]
    assert progress.INTERMAP in seen and progress.POINTMAP in seen, sorted(set(seen))
    first_map = min(seen.index(s) for s in progress.MAP_STAGES)
    assert first_map > 0 and seen[first_map - 1] not in progress.MAP_STAGES  # after the matching's stages


def test_a_missing_timer_fails_loudly(collection_run):
    *_, res = collection_run
    for which, key in (("match", "alignment"), ("correspondence", "pointmap")):
        m, c = copy.copy(res.match), copy.copy(res.correspondence)
        obj = m if which == "match" else c
        obj.timings_s = {k: v for k, v in obj.timings_s.items() if k != key}
        with pytest.raises(KeyError, match=key):
            pipeline.stage_times(m, c, 0.0)


def test_two_shape_mode_is_the_same_typed_result():
    A, B, perm = isometric_pair(n_shapes=2, level=2)
    res = pipeline.run_two_shape(A.shapes[0], B.shapes[0], MethodSettings(k1=20))
    assert res.mode == "two_shape" and res.two_shape is not None
    assert isinstance(res.match, MatchResult) and isinstance(res.correspondence, CorrespondenceResult)
    assert res.base_map.n == B.shapes[0].n_vertices
    assert set(pipeline.STAGES) | {"total"} <= set(res.timings_s)
    js = res.to_json()["two_shape"]
    assert js["strategy"] == "search" and js["synthesized_shapes"] == [] and js["forced_base"] is False


def test_settings_are_validated_before_any_work():
    A, B, _ = isometric_pair(n_shapes=3, level=1)
    for field, value, expect in (("seed", -7, "--seed -7: must be an integer >= 0"),
                                 ("beta", 2.0, "--beta 2: must be in (0, 1]"),
                                 ("alpha", float("nan"), "--alpha nan: must be a finite number"),
                                 ("k1", 0, "--k1 0: must be an integer >= 3"),
                                 ("laplacian", "bogus", "--laplacian 'bogus': must be one of auto, mesh"),
                                 ("refine", "bogus", "--refine 'bogus': must be one of none, rhm"),
                                 ("inner_product", "x", "--inner-product 'x': must be one of")):
        s = dataclasses.replace(MethodSettings(), **{field: value})
        with pytest.raises(SettingsError) as exc:
            pipeline.run_pipeline(A, B, s)
        assert str(exc.value).startswith(expect), str(exc.value)
    with pytest.raises(SettingsError, match="^Seed -1: "):
        MethodSettings(seed=-1).validate({"seed": "Seed"})
    assert MethodSettings().validate() == MethodSettings()
