"""Packaging: per-platform manifests, Blender's validator, and an installed extension that runs.

The install test builds the linux-x64 zip (wheels cached under build/wheel-cache/: the first
run downloads ~85 MB from PyPI), installs it with bpy.ops.extensions.package_install_files
into a temporary user folder in a separate Python process (so the checkout's add-on and
its top-level paths cannot leak in), enables it, and runs the whole flow (sample, match,
labels, UVs) from the installed copy through its batch entry point.
"""
import json
import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools"))

import build_extension as be  # noqa: E402


def test_platform_manifest_sets_only_platforms_and_wheels():
    text = (REPO / "blender_manifest.toml").read_text()
    base = tomllib.loads(text)
    out = tomllib.loads(be.platform_manifest(text, "windows-x64", ["scipy-1.whl", "cvxpy-2.whl"]))
    assert out["platforms"] == ["windows-x64"]
    assert out["wheels"] == ["./wheels/scipy-1.whl", "./wheels/cvxpy-2.whl"]
    for key in set(base) - {"platforms", "wheels"}:
        assert out[key] == base[key], key


def test_staged_package_validates(tmp_path):
    """The staged tree (no wheels) passes bpy's bundled validator; core is a real subpackage."""
    d = be.stage("linux-x64", [], tmp_path)
    assert (d / "__init__.py").is_file() and (d / "core" / "uv_transfer.py").is_file()
    assert not (d / "core").is_symlink() and not any(p.is_symlink() for p in d.rglob("*"))
    assert not (d / "tests").exists() and not (d / "numpy").exists()
    r = be.run_blender_ext("validate", str(d))
    assert r.returncode == 0, r.stdout + r.stderr
    # and the validator does reject a broken manifest (it really checks)
    m = d / "blender_manifest.toml"
    m.write_text(m.read_text().replace('id = "shapecoll"', 'id = "shape coll!"'))
    assert be.run_blender_ext("validate", str(d)).returncode != 0


def test_core_imports_only_relatively():
    """No module of the add-on or the core imports a top-level `core` (it must live inside
    the extension as `bl_ext.<repo>.shapecoll.core`)."""
    bad = []
    for f in list((REPO / "core").glob("*.py")) + list((REPO / "shapecoll_addon").glob("*.py")):
        for i, line in enumerate(f.read_text().splitlines(), 1):
            s = line.strip()
            if s.startswith(("import core", "from core")):
                bad.append(f"{f.name}:{i}: {s}")
    assert not bad, bad


INSTALL_SCRIPT = r'''
import importlib.util, json, os, sys, tempfile
zip_path, report_path, have_pipeline = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="shapecoll_pkgtest_")
repo = os.environ["SHAPECOLL_REPO"]
sys.path = [p for p in sys.path if os.path.abspath(p or ".") != repo]  # nothing from the checkout
import bpy
out = {}
bpy.ops.wm.read_homefile(use_empty=True)
res = bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
out["install"] = sorted(res)
pkg = sys.modules.get("bl_ext.user_default.shapecoll")
out["package"] = None if pkg is None else pkg.__name__
out["core_module"] = "bl_ext.user_default.shapecoll.core" in sys.modules
out["top_level_core"] = importlib.util.find_spec("core") is not None
out["operators"] = [n for n in ("sample", "run", "write_labels", "transfer_uvs") if hasattr(bpy.ops.shapecoll, n)]
site = os.path.join(os.environ["BLENDER_USER_RESOURCES"], "extensions", ".local", "lib",
                    f"python{sys.version_info.major}.{sys.version_info.minor}", "site-packages")
out["site_packages"] = sorted(os.listdir(site)) if os.path.isdir(site) else []
# every shared library the wheels installed loads (dlopen, all symbols bound): the linux
# wheels' libraries are stripped and scipy's are partly left out (tools/build_extension.SLIM)
import ctypes
out["libraries"], out["unloadable"] = 0, []
for root, _dirs, files in os.walk(site):
    for f in sorted(files):
        if f.endswith(".so") or ".so." in f:
            out["libraries"] += 1
            try:
                ctypes.CDLL(os.path.join(root, f))
            except OSError as exc:
                out["unloadable"].append(f"{os.path.relpath(os.path.join(root, f), site)}: {exc}")
if have_pipeline and pkg is not None:
    # the repo's embedded body pair (the demo package needs only bpy/numpy/mathutils/scipy):
    # loaded by its path alone, so that the checkout stays off sys.path
    demo_dir = os.path.join(repo, "demo")
    spec = importlib.util.spec_from_file_location("demo", os.path.join(demo_dir, "__init__.py"),
                                                  submodule_search_locations=[demo_dir])
    demo_pkg = importlib.util.module_from_spec(spec)
    sys.modules["demo"] = demo_pkg  # its modules import each other relatively
    spec.loader.exec_module(demo_pkg)
    chars = importlib.import_module("demo.characters")
    bpy.ops.wm.read_homefile(use_empty=True)
    pair = chars.build_body_pair(texture_size=256)
    batch = importlib.import_module("bl_ext.user_default.shapecoll.batch")
    rep = os.path.join(os.path.dirname(report_path), "flow.json")
    args = ["--source", pair["source"].name, "--target", pair["target"].name, "--frames", "1-10",
            "--uv", "UVMap", "--uv-new", "UVMap_from_source", "--report", rep]
    status = batch.main(args)
    out["flow_status"] = status
    out["expected_matches"] = [list(m) for m in pair["matches"]]
    out["flow"] = json.load(open(rep)) if os.path.isfile(rep) else None
    tgt_meshes = [o for o in bpy.data.objects if o.type == "MESH"]
    out["uv_maps"] = {o.name: [u.name for u in o.data.uv_layers] for o in tgt_meshes}
json.dump(out, open(report_path, "w"))
'''


@pytest.fixture(scope="module")
def linux_zip(tmp_path_factory):
    out = tmp_path_factory.mktemp("dist")
    zips = be.build(("linux-x64",), out_dir=out, build_dir=REPO / "build", log=lambda *a: None)
    return zips["linux-x64"]


def test_linux_zip_contents(linux_zip):
    r = be.run_blender_ext("validate", str(linux_zip))
    assert r.returncode == 0, r.stdout + r.stderr
    with zipfile.ZipFile(linux_zip) as z:
        names = z.namelist()
        manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
    assert manifest["platforms"] == ["linux-x64"]
    wheels = [n for n in names if n.startswith("wheels/")]
    assert sorted("./" + w for w in wheels) == sorted(manifest["wheels"])
    bundled = {Path(w).name.split("-")[0].lower() for w in wheels}
    assert bundled == {"scipy", "cvxpy", "scs", "robust_laplacian", "potpourri3d"}  # no numpy, no unused solver
    # the slimmed wheels: no test suites, no MKL build of scs, no static libraries, no unused
    # scipy subpackages (tools/build_extension.SLIM), RECORD consistent
    import fnmatch
    import io

    with zipfile.ZipFile(linux_zip) as z:
        for w in wheels:
            patterns = be.slim_patterns(Path(w).name.split("-")[0])
            if not patterns:
                continue
            with zipfile.ZipFile(io.BytesIO(z.read(w))) as wz:
                members = {m for m in wz.namelist() if not m.endswith("/")}
                assert not [m for m in members if any(fnmatch.fnmatch(m, p) for p in patterns)], w
                record = next(m for m in members if m.endswith(".dist-info/RECORD"))
                rows = [row.split(",") for row in wz.read(record).decode().splitlines() if row]
                listed = {row[0] for row in rows}
                assert listed == members, (w, sorted(listed ^ members)[:5])
                # hashes and sizes match what is there (stripped libraries get new ones)
                bad = [r[0] for r in rows if r[1] and (be._record_hash(wz.read(r[0])) != r[1]
                                                       or int(r[2]) != wz.getinfo(r[0]).file_size)]
                assert not bad, (w, bad[:5])
    size_mib = linux_zip.stat().st_size / 2**20
    print(f"\nlinux-x64 zip: {size_mib:.1f} MiB")
    assert size_mib < 40  # issue 16's goal (84 MiB before any slimming, 48.1 before the static libraries went)
    assert all("cp311" in w or "abi3" in w or "py3-none-any" in w for w in wheels)
    assert all(("manylinux" in w) or w.endswith("none-any.whl") for w in wheels)
    assert "core/uv_transfer.py" in names and "__init__.py" in names and "uv.py" in names
    assert not any(n.startswith(("tests/", "demo/", ".venv/")) for n in names)


def test_install_enable_and_run_from_installed_copy(linux_zip, tmp_path):
    have_pipeline = (REPO / "core" / "pipeline.py").is_file()
    script = tmp_path / "install_flow.py"
    script.write_text(INSTALL_SCRIPT)
    report = tmp_path / "out.json"
    env = dict(os.environ, SHAPECOLL_REPO=str(REPO), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    r = subprocess.run([sys.executable, str(script), str(linux_zip), str(report), "1" if have_pipeline else "0"],
                       capture_output=True, text=True, env=env, cwd=str(tmp_path), timeout=900)
    assert r.returncode == 0 and report.is_file(), r.stdout[-3000:] + r.stderr[-3000:]
    out = json.loads(report.read_text())
    assert out["install"] == ["FINISHED"]
    assert out["package"] == "bl_ext.user_default.shapecoll" and out["core_module"]
    assert not out["top_level_core"]
    assert {"scipy", "cvxpy", "scs", "robust_laplacian", "potpourri3d"} <= set(out["site_packages"])
    assert not {"clarabel", "osqp", "jinja2"} & set(out["site_packages"])
    assert "numpy" not in out["site_packages"]
    assert out["libraries"] > 50 and not out["unloadable"], out["unloadable"][:5]
    assert "lib" not in out["site_packages"]  # geometry-central's static library is not installed
    assert "transfer_uvs" in out["operators"]
    if not have_pipeline:
        pytest.skip("core/pipeline.py is not in this checkout yet: installed and enabled, flow not run")
    assert out["flow_status"] in (0, None), r.stderr[-3000:]
    flow = out["flow"]
    assert [list(m) for m in flow["matches"]] == out["expected_matches"]
    assert flow["uv"]["uv_map"] == "UVMap_from_source" and flow["uv"]["straddling_after"] == 0
    assert any("UVMap_from_source" in maps for maps in out["uv_maps"].values())


@pytest.mark.skipif(not os.environ.get("SHAPECOLL_SLOW_TESTS"), reason="set SHAPECOLL_SLOW_TESTS=1 (builds all "
                    "four zips: ~7 s from build/wheel-cache, ~2 min and ~200 MB of downloads without it)")
def test_every_platform_zip_is_under_40_mib(tmp_path):
    """Issue 16's goal: every platform's zip < 40 MiB, each validated by Blender's validator
    (be.build validates the staged tree and the zip), every bundled wheel for its platform."""
    zips = be.build(be.PLATFORMS, out_dir=tmp_path, build_dir=REPO / "build", log=lambda *a: None)
    sizes = {p: z.stat().st_size / 2**20 for p, z in zips.items()}
    print("\n" + ", ".join(f"{p} {s:.1f} MiB" for p, s in sizes.items()))
    assert set(sizes) == set(be.PLATFORMS)
    assert all(s < 40 for s in sizes.values()), sizes
    for plat, z in zips.items():
        with zipfile.ZipFile(z) as zf:
            wheels = [n for n in zf.namelist() if n.startswith("wheels/")]
        assert {Path(w).name.split("-")[0].lower() for w in wheels} == \
            {"scipy", "cvxpy", "scs", "robust_laplacian", "potpourri3d"}, plat
        want = {"linux-x64": "manylinux", "windows-x64": "win_amd64", "macos-arm64": "macosx",
                "macos-x64": "macosx"}[plat]
        assert all(want in w or w.endswith("none-any.whl") for w in wheels), (plat, wheels)
