"""Build installable Blender extension zips, one per platform.

    python tools/build_extension.py [--platform linux-x64 ...] [--out dist] [--offline]

For each platform a staging folder build/staging/<platform>/ is filled with
    blender_manifest.toml   the repo's manifest with `platforms` = [<platform>] and
                            `wheels` = the bundled wheel files
    *.py                    shapecoll_addon/* (the package root of the extension)
    core/                   core/*.py copied as real files (the repo has a symlink): the
                            add-on imports it relatively, so no top-level `core` module
                            reaches Blender's sys.path
    wheels/                 cp311 wheels of the runtime dependencies for that platform
then Blender's own builder (bl_pkg/cli/blender_ext.py shipped in the bpy module) validates
and zips it into <out>/shapecoll-<version>-<platform>.zip.

Wheels: scipy, cvxpy and scs (the certificate's SDP solver, the only one the core asks
cvxpy for), robust-laplacian and potpourri3d (imported by the core's Laplacian and
geodesics). NOT numpy: Blender ships it, and a bundled numpy would override Blender's own.
Not the solvers cvxpy only probes for (clarabel, osqp and osqp's jinja2 + markupsafe):
cvxpy imports without them. Downloaded with `pip download --only-binary=:all:
--python-version 3.11 --platform <tag> --no-deps NAME==VER` into
build/wheel-cache/<platform>/ and reused from there (--offline: use the cache only, fail if
something is missing). Every wheel is bundled slimmed (`slim_wheel`, SLIM: the same wheel
without the listed members, deflated at level 9, its RECORD rewritten, written to
build/wheel-cache/<platform>/slim/): scipy and cvxpy without their test suites; scipy
without the subpackages nothing imports (io, odr, cluster, fftpack, datasets, misc), the
scipy.stats tables and samplers only Sobol / stats.sampling load, and its Cython/C sources;
scs without its MKL build (scs._scs_mkl, 31 MB of the 43 MB linux wheel; without it scs's
automatic choice is its bundled QDLDL build, which gives the same PM-SDP bounds to 1e-7 and
is no slower on the sizes used: cat/lion 0.4 s instead of 1.1 s) and without the indirect,
dense and Accelerate builds nothing asks for; robust-laplacian and potpourri3d without the
static geometry-central library (lib/, link time only: 4.5 MB of the linux zip, 10.4 MB of
the windows one). On linux-x64 the ELF extension modules are stripped of their static
symbol tables (binutils `strip --strip-unneeded`, 1.0 MiB; not the libraries auditwheel
grafted into <name>.libs/, which strip breaks). Zips, measured: linux-x64 39.6,
windows-x64 36.5, macos-arm64 23.2, macos-x64 26.2 MiB (scs's own OpenBLAS is 11.5 MiB of
the linux one: it cannot share scipy's, whose symbols are renamed scipy_*).
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# Runtime dependencies bundled as wheels, pinned to the versions the project is tested with.
WHEELS = {
    "scipy": "1.17.1",
    "cvxpy": "1.7.5",
    "scs": "3.3.2",
    "robust-laplacian": "1.1.0",
    "potpourri3d": "1.4.0",
}
# members left out of a bundled wheel (fnmatch patterns on the archive path; see the docstring)
SLIM = {
    # subpackages nothing imports (neither the core, cvxpy, scs, robust-laplacian, potpourri3d
    # nor the scipy modules they import: `import cvxpy` pulls in stats, signal, interpolate,
    # integrate, ndimage, fft, special, optimize), and the Cython/C sources of the build
    "scipy": ("*/tests/*", "scipy/io/*", "scipy/odr/*", "scipy/cluster/*", "scipy/fftpack/*",
              "scipy/datasets/*", "scipy/misc/*", "*.pyx", "*.pxd", "*.pxi", "*.h",
              # scipy.stats' quasi-Monte Carlo tables and UNU.RAN samplers: loaded only by
              # scipy.stats.qmc.Sobol and scipy.stats.sampling, which nothing calls
              "scipy/stats/_sobol_direction_numbers.npz", "scipy/stats/_unuran/*"),
    "cvxpy": ("*/tests/*",),
    # only scs._scs_direct (QDLDL) is loaded: the MKL build, the indirect (CG), dense and
    # Accelerate builds are each loaded only when asked for by name
    "scs": ("scs/_scs_mkl*", "scs/LICENSE-INTEL-MKL.txt", "scs/_scs_indirect*", "scs/_scs_dense*",
            "scs/_scs_accelerate*"),
    # the static geometry-central library the bindings were linked with (link time only; both
    # wheels would extract it to the same site-packages/lib/ path)
    "robust-laplacian": ("lib/*",),
    "potpourri3d": ("lib/*",),
}
# where a pinned version has no cp311 wheel for a platform, the newest that has one
PLATFORM_PINS = {
    "macos-x64": {"scs": "3.2.8"},  # scs 3.3.x ships no macOS x86_64 wheels
    # scs 3.3.2's win_amd64 wheel carries a 51 MB OpenBLAS DLL (12.7 MB zipped), 3.3.1's a
    # 28 MB one (7.5 MB zipped): the difference between a 41.4 and a 36.6 MiB zip
    "windows-x64": {"scs": "3.3.1"},
}
NEVER_BUNDLED = ("numpy",)
# platforms whose wheels' ELF libraries are stripped of their static symbol tables (_strip_elf)
STRIP_PLATFORMS = ("linux-x64",)

# Blender platform -> pip platform tags (a wheel matching any of them is accepted)
PLATFORM_TAGS = {
    "linux-x64": ["manylinux_2_17_x86_64", "manylinux2014_x86_64", "manylinux_2_27_x86_64",
                  "manylinux_2_28_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": ["macosx_11_0_arm64", "macosx_12_0_arm64", "macosx_13_0_arm64", "macosx_14_0_arm64"],
    "macos-x64": ["macosx_10_9_x86_64", "macosx_10_13_x86_64", "macosx_10_14_x86_64", "macosx_10_15_x86_64",
                  "macosx_11_0_x86_64", "macosx_12_0_x86_64", "macosx_13_0_x86_64", "macosx_14_0_x86_64"],
}
PLATFORMS = tuple(PLATFORM_TAGS)


class BuildError(RuntimeError):
    pass


def blender_ext_script() -> Path:
    """Path of bl_pkg/cli/blender_ext.py inside the installed bpy module."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    roots = []
    if spec is not None and spec.submodule_search_locations:
        roots += list(spec.submodule_search_locations)
    elif spec is not None and spec.origin:
        roots.append(os.path.dirname(spec.origin))
    roots.append(str(REPO / ".venv" / "lib" / "python3.11" / "site-packages" / "bpy"))
    for root in roots:
        hits = sorted(glob.glob(os.path.join(root, "**", "addons_core", "bl_pkg", "cli", "blender_ext.py"),
                                recursive=True))
        if hits:
            return Path(hits[-1])
    raise BuildError("blender_ext.py not found: install the bpy module (pip install bpy) in this Python")


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


def slim_patterns(name: str) -> tuple[str, ...]:
    """SLIM's patterns for the distribution `name` (any spelling: robust_laplacian, robust-laplacian)."""
    return next((v for k, v in SLIM.items() if _norm(k) == _norm(name)), ())


def cached_wheel(cache: Path, name: str, version: str) -> Path | None:
    for whl in sorted(cache.glob("*.whl")):
        parts = whl.name.split("-")
        if len(parts) >= 5 and _norm(parts[0]) == _norm(name) and parts[1] == version:
            return whl
    return None


def fetch_wheels(platform: str, cache_root: Path, offline: bool = False, log=print) -> list[Path]:
    """The platform's wheels, from the cache or downloaded into it."""
    cache = cache_root / platform
    cache.mkdir(parents=True, exist_ok=True)
    out = []
    for name, version in {**WHEELS, **PLATFORM_PINS.get(platform, {})}.items():
        whl = cached_wheel(cache, name, version)
        if whl is None:
            if offline:
                raise BuildError(f"{platform}: {name}=={version} is not in {cache} and --offline was given")
            cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
                   "--only-binary=:all:", "--no-deps", "--python-version", "3.11", "--implementation", "cp",
                   "--abi", "cp311", "--abi", "abi3", "--abi", "none", "-d", str(cache), f"{name}=={version}"]
            for tag in PLATFORM_TAGS[platform]:
                cmd += ["--platform", tag]
            log(f"  downloading {name}=={version} for {platform}")
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                raise BuildError(f"{platform}: pip could not download {name}=={version}:\n{r.stderr.strip()[-2000:]}")
            whl = cached_wheel(cache, name, version)
            if whl is None:
                raise BuildError(f"{platform}: pip downloaded no wheel for {name}=={version} into {cache}")
        out.append(whl)
    return out


def _strip_elf(data: bytes) -> bytes:
    """`data` (an ELF shared object) without its static symbol table and debug sections
    (binutils `strip --strip-unneeded`: the dynamic symbols it links and is loaded by stay);
    the original when stripping does not make it smaller."""
    import tempfile

    exe = shutil.which("strip")
    if exe is None:
        raise BuildError("binutils' `strip` is needed to build linux-x64 (apt-get install binutils)")
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "lib.so"
        f.write_bytes(data)
        r = subprocess.run([exe, "--strip-unneeded", str(f)], capture_output=True, text=True)
        if r.returncode != 0:
            raise BuildError(f"strip failed: {r.stderr.strip()}")
        out = f.read_bytes()
    return out if len(out) < len(data) else data


def _record_hash(data: bytes) -> str:
    import base64
    import hashlib

    return "sha256=" + base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()


SLIM_WHEEL_VERSION = 2  # bumped when slim_wheel's output changes for the same settings


def slim_wheel(whl: Path, patterns, out_dir: Path, strip: bool = False) -> Path:
    """A copy of wheel `whl` in out_dir (same file name) without the members matching any of
    `patterns` (fnmatch), with its ELF members stripped when `strip` (_strip_elf), every member
    deflated at level 9, RECORD rewritten to list what is left with the hash and size of what
    changed; reused when newer than whl and made with the same settings (listed in
    <name>.patterns beside it)."""
    import csv
    import fnmatch
    import io
    import zipfile

    out = out_dir / whl.name
    stamp = out_dir / (whl.name + ".patterns")
    listed = "\n".join(patterns) + f"\nstrip={strip}\nslim_wheel={SLIM_WHEEL_VERSION}\n"
    if (out.is_file() and out.stat().st_mtime >= whl.stat().st_mtime and stamp.is_file()
            and stamp.read_text() == listed):
        return out
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    with zipfile.ZipFile(whl) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=9) as dst:
        kept = [i for i in src.infolist() if not any(fnmatch.fnmatch(i.filename, p) for p in patterns)]
        names = {i.filename for i in kept}
        record = next((n for n in names if n.endswith(".dist-info/RECORD")), None)
        if record is None:
            raise BuildError(f"{whl.name}: no .dist-info/RECORD in the wheel")
        changed = {}  # member -> new bytes
        for info in kept:
            if info.filename == record or info.is_dir():
                continue
            data = src.read(info.filename)
            # not the libraries auditwheel grafted into <name>.libs/: strip breaks
            # libscipy_openblas ("ELF load command address/offset not page-aligned")
            if strip and data[:4] == b"\x7fELF" and ".libs/" not in info.filename:
                new = _strip_elf(data)
                if new is not data:
                    changed[info.filename] = new
        for info in kept:
            data = changed.get(info.filename)
            if data is None:
                data = src.read(info.filename)
            if info.filename == record:
                rows = [r for r in csv.reader(io.StringIO(data.decode())) if r and r[0] in names]
                for r in rows:
                    if r[0] in changed and len(r) >= 3:
                        r[1], r[2] = _record_hash(changed[r[0]]), str(len(changed[r[0]]))
                buf = io.StringIO()
                csv.writer(buf, lineterminator="\n").writerows(rows)
                data = buf.getvalue().encode()
            dst.writestr(info, data, compresslevel=9)
    os.replace(tmp, out)
    stamp.write_text(listed)
    return out


def bundled_wheels(wheels: list[Path], cache: Path, strip: bool = False) -> list[Path]:
    """The wheels as bundled: those named in SLIM slimmed (slim_wheel into cache/slim/), their
    ELF libraries stripped when `strip` (linux-x64)."""
    out = []
    for whl in wheels:
        patterns = slim_patterns(whl.name.split("-")[0])
        out.append(slim_wheel(whl, patterns, cache / "slim", strip=strip) if patterns or strip else whl)
    return out


def _toml_list(values: list[str]) -> str:
    if not values:
        return "[]"
    return "[\n" + "".join(f'    "{v}",\n' for v in values) + "]"


def platform_manifest(text: str, platform: str, wheel_names: list[str]) -> str:
    """The manifest text with `platforms` and `wheels` set (only those two keys change)."""
    out = text
    for key, value in (("platforms", _toml_list([platform])),
                       ("wheels", _toml_list([f"./wheels/{w}" for w in wheel_names]))):
        pat = re.compile(rf"^{key}\s*=\s*\[[^\]]*\]", re.M)
        if pat.search(out):
            out = pat.sub(lambda _m: f"{key} = {value}", out, count=1)
        else:  # insert before the first table
            m = re.search(r"^\[", out, re.M)
            pos = m.start() if m else len(out)
            out = out[:pos] + f"{key} = {value}\n\n" + out[pos:]
    tomllib.loads(out)  # must stay valid TOML
    return out


def _copy_py_tree(src: Path, dst: Path, skip=()) -> None:
    dst.mkdir(parents=True, exist_ok=True)
    for entry in sorted(src.iterdir()):
        if entry.name in skip or entry.name == "__pycache__" or entry.name.startswith("."):
            continue
        if entry.is_dir() and not entry.is_symlink():
            _copy_py_tree(entry, dst / entry.name)
        elif entry.is_file() and entry.suffix in (".py", ".json", ".txt", ".md"):
            shutil.copy2(entry, dst / entry.name)


def stage(platform: str, wheels: list[Path], staging_root: Path) -> Path:
    """Fill build/staging/<platform>/ (emptied first) and return it."""
    d = staging_root / platform
    if d.exists():
        shutil.rmtree(d)
    _copy_py_tree(REPO / "shapecoll_addon", d, skip=("core",))
    _copy_py_tree(REPO / "core", d / "core")
    (d / "wheels").mkdir()
    for w in wheels:
        if _norm(w.name.split("-")[0]) in NEVER_BUNDLED:
            raise BuildError(f"{w.name}: numpy must never be bundled (Blender ships it)")
        shutil.copy2(w, d / "wheels" / w.name)
    text = (REPO / "blender_manifest.toml").read_text()
    (d / "blender_manifest.toml").write_text(platform_manifest(text, platform, [w.name for w in wheels]))
    return d


def run_blender_ext(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(blender_ext_script()), *args], capture_output=True, text=True)


def validate(path: Path) -> None:
    r = run_blender_ext("validate", str(path))
    if r.returncode != 0:
        raise BuildError(f"blender_ext.py validate {path} failed:\n{r.stdout}{r.stderr}")


def build(platforms=PLATFORMS, out_dir: Path = REPO / "dist", build_dir: Path = REPO / "build",
          offline: bool = False, log=print) -> dict[str, Path]:
    """Build one zip per platform; returns {platform: zip path}."""
    manifest = tomllib.loads((REPO / "blender_manifest.toml").read_text())
    version = manifest["version"]
    ext_id = manifest["id"]
    out_dir.mkdir(parents=True, exist_ok=True)
    zips = {}
    for plat in platforms:
        if plat not in PLATFORM_TAGS:
            raise BuildError(f"unknown platform {plat!r} (use {', '.join(PLATFORMS)})")
        log(f"{plat}:")
        wheels = bundled_wheels(fetch_wheels(plat, build_dir / "wheel-cache", offline=offline, log=log),
                                build_dir / "wheel-cache" / plat, strip=plat in STRIP_PLATFORMS)
        d = stage(plat, wheels, build_dir / "staging")
        validate(d)
        target = out_dir / f"{ext_id}-{version}-{plat}.zip"
        if target.exists():
            target.unlink()
        r = run_blender_ext("build", "--source-dir", str(d), "--output-filepath", str(target))
        if r.returncode != 0 or not target.exists():
            raise BuildError(f"blender_ext.py build failed for {plat}:\n{r.stdout}{r.stderr}")
        validate(target)
        log(f"  {target} ({target.stat().st_size / 2**20:.1f} MiB)")
        zips[plat] = target
    return zips


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--platform", action="append", choices=PLATFORMS,
                   help="platform to build (repeatable; default: all four)")
    p.add_argument("--out", default=str(REPO / "dist"), help="output folder for the zips (default: dist/)")
    p.add_argument("--build-dir", default=str(REPO / "build"), help="staging + wheel cache (default: build/)")
    p.add_argument("--offline", action="store_true", help="use cached wheels only")
    p.add_argument("--json", action="store_true", help="print {platform: [path, bytes]} as JSON at the end")
    args = p.parse_args(argv)
    try:
        zips = build(tuple(args.platform or PLATFORMS), Path(args.out), Path(args.build_dir), args.offline)
    except BuildError as exc:
        print(f"build_extension: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps({k: [str(v), v.stat().st_size] for k, v in zips.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
