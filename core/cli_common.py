"""What the command-line commands share: settings from flags (validated), the output
folder's files written atomically, stale maps removed."""
from __future__ import annotations

import glob
import os

from .outputs import atomic_path, write_json
from .settings import LAPLACIANS, MethodSettings

P2P_GLOB = "p2p_B*_A*.npz"


def p2p_filename(i: int, j: int) -> str:
    """File name of the map from B's shape j to A's shape i."""
    return f"p2p_B{j}_A{i}.npz"


def add_method_flags(parser) -> None:
    """--beta, --k1, --k2, --alpha, --laplacian (the method's settings; defaults: the method's)."""
    d = MethodSettings()
    parser.add_argument("--beta", type=float, default=None,
                        help=f"share of MDS energy kept, in (0, 1] (default {d.beta})")
    parser.add_argument("--k1", type=int, default=None, help=f"basis size on base shapes (default {d.k1})")
    parser.add_argument("--k2", type=int, default=None,
                        help="basis size on the other shapes (default: the k2 -> infinity limit)")
    parser.add_argument("--alpha", type=float, default=None,
                        help=f"weight of the Laplacian-commutativity regularizer (default {d.alpha})")
    parser.add_argument("--laplacian", choices=LAPLACIANS, default=None,
                        help=f"Laplacian: mesh, pieces, point_cloud, or auto (default {d.laplacian})")


def method_settings(args, **fixed) -> MethodSettings:
    """MethodSettings from the flags present on args (None = the method's default) and
    `fixed` values, validated (SettingsError naming the flag)."""
    s = MethodSettings(**fixed)
    for name in MethodSettings.field_names():
        v = getattr(args, name, None)
        if v is not None and name not in fixed:
            setattr(s, name, v)
    return s.validate()


def write_results(out_dir: str, payload: dict, maps: list) -> list[str]:
    """Write maps [(PointMap)] as p2p_B<j>_A<i>.npz and payload as result.json into out_dir
    (created), each atomically; p2p_*.npz of an earlier run that this run did not write are
    removed, so the folder holds one consistent result. Returns the map file names."""
    os.makedirs(out_dir, exist_ok=True)
    names = []
    for pm in maps:
        name = p2p_filename(pm.source_index, pm.target_index)
        with atomic_path(os.path.join(out_dir, name)) as tmp:
            pm.save_npz(tmp)
        names.append(name)
    for old in glob.glob(os.path.join(out_dir, P2P_GLOB)):
        if os.path.basename(old) not in names:
            os.remove(old)
    write_json(os.path.join(out_dir, "result.json"), payload, default=float)
    return names
