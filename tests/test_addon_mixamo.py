"""Mixamo characters through the headless batch entry point (../shared/data, not
redistributable: skipped when absent; slow: SHAPECOLL_SLOW_TESTS=1), the benchmark pairs of
tests/character_scenes.py:

- X Bot -> Y Bot (each ~50 pieces: *_Surface + *_Joints under one armature), the same 12
  frames of "dance1" on both: every frame must be matched to itself;
- Soldier -> Michelle, Soldier driven by Michelle's dance-01 retargeted by bone name.

Both report the bone agreement of the dense map (issue 12), equal to the shared tool's
reading of the saved .blend; thresholds sit a little below the numbers measured on
2026-12-16 (default settings, the rig's skin weights guiding the map; benchmarks/
bench_characters.py also prints --no-rig): X Bot -> Y Bot 0.994 (rest-pose baseline 0.645;
0.522 before the rig and motion guides), 12/12, 164 s; Soldier -> Michelle 0.943 (baseline
0.235: Soldier's rest stands turned 137 degrees from Michelle's; 0.113 before), 10/12, 84 s
(batch runs on the shared 2-core machine under load 12); 12/12 and 0.962 since the pieces
operator of core/laplacian.py (2026-12-18). Prints the times."""
import json
import os
import subprocess
import sys
import time

import pytest

from blender_env import REPO, fresh_scene
from conftest import DATA, require_data

import character_scenes as cs  # noqa: E402
from shapecoll_addon import batch, labels  # noqa: E402

TOOL = DATA.parent / "tools" / "bone_agreement.py"
SLOW = pytest.mark.skipif(os.environ.get("SHAPECOLL_SLOW_TESTS") != "1",
                          reason="slow (2-16 min each on the shared 2-core machine): set SHAPECOLL_SLOW_TESTS=1")


def _batch(builder, tmp_path) -> tuple[dict, dict]:
    """Build the pair, run batch.py with --report and --save; (pair, report). Compares the
    report's bone agreement with ../shared/tools/bone_agreement.py when it is there."""
    fresh_scene()
    t0 = time.perf_counter()
    pair = builder()
    t_build = time.perf_counter() - t0
    rep, blend = tmp_path / "r.json", tmp_path / "r.blend"
    t0 = time.perf_counter()
    code = batch.main(["--source", pair["source"].name, "--target", pair["target"].name, "--frames", pair["frames"],
                       "--report", str(rep), "--save", str(blend)])
    dt = time.perf_counter() - t0
    assert code == 0
    r = json.loads(rep.read_text())
    print(f"\n{pair['name']}: build {t_build:.1f} s; batch run {dt:.1f} s ({r['time_s']}); "
          f"{r['n_source_vertices']} / {r['n_target_vertices']} vertices; alignment error {r['alignment_error']:.3f}; "
          f"bone agreement {r['bone_agreement']:.3f} (baseline {r['bone_agreement_baseline']:.3f}); "
          f"matches {r['matches']}")
    if TOOL.exists():
        out = subprocess.run([sys.executable, str(TOOL), str(blend)], capture_output=True, text=True, timeout=900,
                             cwd=REPO)
        assert out.returncode == 0, out.stderr[-2000:]
        tool = {k: float(v) for k, v in (line.split()[:2] for line in out.stdout.splitlines()
                                         if line.startswith(("bone_agreement", "rest_pose")))}
        assert abs(tool["bone_agreement"] - r["bone_agreement"]) <= 0.0006
        assert abs(tool["rest_pose_nearest_baseline"] - r["bone_agreement_baseline"]) <= 0.0006
    return pair, r


@SLOW
def test_mixamo_same_dance_frames_match_themselves(tmp_path):
    require_data("mixamo_xbot_ybot")
    pair, r = _batch(cs.xbot_ybot, tmp_path)
    right = sum(a == b for a, b in r["matches"])
    assert len(r["matches"]) == 12
    assert right == 12, f"{right}/12 frames matched to themselves"
    doc = labels.read_matches(pair["target"])
    assert doc["source"] == pair["source"].name and len(doc["pairs"]) == 12
    assert r["bone_map_size"] == 67 and r["used_rig"] is True
    assert r["bone_agreement"] > 0.97 and r["bone_agreement_baseline"] > 0.62


@SLOW
def test_soldier_to_michelle_on_one_retargeted_clip(tmp_path):
    require_data("threejs_characters")
    _, r = _batch(cs.soldier_michelle, tmp_path)
    right = sum(a == b for a, b in r["matches"])
    assert r["bone_map_size"] == 49 and right == 12, r["matches"]
    assert r["used_rig"] is True
    assert r["bone_agreement"] > 0.92 and r["bone_agreement_baseline"] > 0.21
