"""Check the exports with real clients, as a pipeline would read them.

Makes a UV-textured character (the shipped Lee Perry-Smith scan, which keeps its source's UVs,
given a generated checker texture through its MTL), runs ``python main.py clone`` on it (GLB,
OBJ, USD; once keeping the unused vertices, once with ``--drop-unused-vertices``) and
``python main.py apply`` to a GLB, then:

- Khronos glTF-Validator on every GLB written (``--gltf-validator``: a folder whose
  ``node_modules`` has ``gltf-validator``, e.g. after ``npm install gltf-validator``);
- Blender (``blender -b``, ``tools/blender_inspect_glb.py``) on each clone GLB: UV layers,
  materials with their base-colour image, vertex count against the GLB's, every shape key
  named and moving;
- USD's validators (``pxr.UsdValidation``, every registered one) on the USD files.

Prints one line per check and ``ALL CHECKS PASSED`` or the failures; exit status 1 on failure.

    python tools/check_exports.py --gltf-validator ~/gltfv [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

_JS = """
const fs = require('fs'); const v = require('gltf-validator');
(async () => { for (const f of process.argv.slice(2)) {
  const r = await v.validateBytes(new Uint8Array(fs.readFileSync(f)));
  console.log(JSON.stringify({file: f, errors: r.issues.numErrors, warnings: r.issues.numWarnings,
    infos: r.issues.numInfos, messages: r.issues.messages.slice(0, 5)}));
} })();
"""


def _character(work: Path) -> Path:
    """The shipped scan with a checker texture in its MTL, and its landmarks beside it."""
    from PIL import Image

    models = ROOT / "resources" / "models"
    mesh = work / "lee_perry_smith.obj"
    shutil.copyfile(models / "lee_perry_smith.obj", mesh)
    shutil.copyfile(
        models / "lee_perry_smith.landmarks.json", work / "lee_perry_smith.landmarks.json"
    )
    ij = (np.indices((512, 512)) // 32).sum(axis=0) % 2
    rgb = np.stack([80 + 140 * ij, 60 + 60 * ij, 200 - 120 * ij], axis=-1).astype(np.uint8)
    Image.fromarray(rgb).save(work / "checker.png")
    (work / "lee_perry_smith.mtl").write_text("newmtl defaultMat\nKd 1 1 1\nmap_Kd checker.png\n")
    return mesh


def _run(args: list[str]) -> str:
    done = subprocess.run(
        [sys.executable, str(ROOT / "main.py"), *args], capture_output=True, text=True
    )
    if done.returncode:
        raise SystemExit(f"failed: main.py {' '.join(args)}\n{done.stderr}")
    return done.stdout + done.stderr


def _glb_counts(path: Path) -> tuple[int, list[str]]:
    data = path.read_bytes()
    doc = json.loads(data[20 : 20 + struct.unpack_from("<I", data, 12)[0]])
    prim = doc["meshes"][0]["primitives"][0]
    return doc["accessors"][prim["attributes"]["POSITION"]]["count"], doc["meshes"][0]["extras"][
        "targetNames"
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--gltf-validator", required=True, help="folder with node_modules/gltf-validator"
    )
    ap.add_argument("--blender", default="blender")
    ap.add_argument(
        "--app",
        action="store_true",
        help="also export from the application (tools/app_export.py under xvfb-run)",
    )
    ap.add_argument("--out", help="keep the files here (default: a temporary folder)")
    args = ap.parse_args(argv)
    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="check_exports_"))
    work.mkdir(parents=True, exist_ok=True)
    failures: list[str] = []

    def check(ok: bool, line: str) -> None:
        print(("ok    " if ok else "FAIL  ") + line)
        if not ok:
            failures.append(line)

    mesh = _character(work)
    kept, dropped = work / "kept", work / "dropped"
    note = _run(["clone", "--mesh", str(mesh), "--out", str(kept), "--obj", "--usd", "usda"])
    print("clone (vertices kept):", next((ln for ln in note.splitlines() if "no face" in ln), ""))
    _run(["clone", "--mesh", str(mesh), "--out", str(dropped), "--usd", "usdc",
          "--normal-deltas", "--drop-unused-vertices"])  # fmt: skip
    _run(["apply", "--mesh", str(mesh), "--expression", "smile", "--out", str(work / "smile.glb")])
    blender_glbs = [kept / "lee_perry_smith.glb", dropped / "lee_perry_smith.glb"]
    if args.app:
        done = subprocess.run(
            ["xvfb-run", "-a", "-s", "-screen 0 1600x1000x24", sys.executable,
             str(ROOT / "tools" / "app_export.py"), str(mesh), str(work / "app")],
            capture_output=True, text=True,
        )  # fmt: skip
        check(done.returncode == 0, "the application's export: " + (
            next((ln for ln in done.stdout.splitlines() if ln.startswith("APP_EXPORT")), "")
            or done.stderr[-300:]
        ))  # fmt: skip
        blender_glbs.append(work / "app" / "lee_perry_smith.glb")
    glbs = sorted(work.rglob("*.glb"))

    # glTF-Validator
    js = work / "validate.js"
    js.write_text(_JS)
    env = {"NODE_PATH": str(Path(args.gltf_validator).resolve() / "node_modules")}
    done = subprocess.run(
        ["node", str(js), *map(str, glbs)], capture_output=True, text=True, env=env, check=True
    )
    for line in done.stdout.splitlines():
        r = json.loads(line)
        codes = ",".join(m["code"] for m in r["messages"])
        check(
            r["errors"] == 0 and r["warnings"] == 0,
            f"glTF-Validator {Path(r['file']).relative_to(work)}: {r['errors']} errors, "
            f"{r['warnings']} warnings, {r['infos']} infos {codes}",
        )

    # Blender
    inspect = ROOT / "tools" / "blender_inspect_glb.py"
    for glb in blender_glbs:
        done = subprocess.run(
            [args.blender, "-b", "--factory-startup", "--python", str(inspect), "--", str(glb)],
            capture_output=True, text=True,
        )  # fmt: skip
        found = [ln for ln in done.stdout.splitlines() if ln.startswith("INSPECT ")]
        if not found:
            check(False, f"Blender could not import {glb}: {done.stderr[-300:]}")
            continue
        (ob,) = json.loads(found[0][8:])["objects"]
        count, names = _glb_counts(glb)
        where = glb.relative_to(work)
        print(
            f"Blender {where}: "
            + json.dumps({k: ob[k] for k in ("vertices", "polygons", "uv_layers", "materials")})
        )
        check(len(ob["uv_layers"]) == 1, f"Blender {where}: one UV layer ({ob['uv_layers']})")
        images = [i for m in ob["materials"] for i in m["images"] if i["base_color"]]
        check(
            len(ob["materials"]) == 1 and len(images) == 1,
            f"Blender {where}: material {ob['materials'][0]['name']} with base-colour "
            f"texture {images[0]['size'] if images else None}",
        )
        unused = 0 if where.parts[0] == "dropped" else _unused(mesh)
        check(
            ob["vertices"] == count - unused,
            f"Blender {where}: {ob['vertices']} vertices, the GLB has {count}"
            + (f" of which {unused} on no face (Blender drops those)" if unused else ""),
        )
        keys = {k["name"]: k["max_move"] for k in ob["shape_keys"]}
        check(
            list(keys) == names and all(v > 1e-5 for v in keys.values()),
            f"Blender {where}: {len(keys)} shape keys named as the targets, each moving "
            f"(least {min(keys.values()):.4g})",
        )

    # USD
    from pxr import Usd, UsdValidation

    from app.io.meshes import read_mesh
    from app.io.usd import read_usd_shapes

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    for usd in sorted(work.rglob("*.usd[ac]")):
        errors = UsdValidation.ValidationContext(validators).Validate(Usd.Stage.Open(str(usd)))
        points, _, _, uv, shapes = read_usd_shapes(usd)
        check(
            not errors,
            f"USD {usd.relative_to(work)}: {len(validators)} validators, {len(errors)} errors; "
            f"{len(points)} points, {len(shapes)} blend shapes, "
            f"st {None if uv is None else uv.shape}",
        )
        for e in errors[:5]:
            print("      ", e.GetMessage())
    src = read_mesh(mesh)
    points, _, _, _, _ = read_usd_shapes(kept / "lee_perry_smith.usda")
    check(
        np.array_equal(points, src.vertices.astype(np.float32)),
        "USD kept/lee_perry_smith.usda: the points are the file's vertices, in order",
    )
    print("ALL CHECKS PASSED" if not failures else f"{len(failures)} CHECKS FAILED")
    return 1 if failures else 0


def _unused(mesh: Path) -> int:
    from app.io.meshes import read_mesh

    return read_mesh(mesh).n_unused


if __name__ == "__main__":
    raise SystemExit(main())
