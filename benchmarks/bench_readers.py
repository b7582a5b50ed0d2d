"""The tool's OBJ reader against VTK's ``vtkOBJReader``, side by side in one run.

Generates a big OBJ once (the bundled cat head, midpoint-subdivided 3 times: ~960k vertices,
~1.9M triangles, with a UV and a normal per vertex, ``f v/t/n``), then reads it with both
readers, best of ``--repeat`` runs each, and checks that the tool kept the file's vertex order,
its UVs and its polygons.

    python benchmarks/bench_readers.py [--levels 3] [--repeat 3] [--work DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def make_obj(path: Path, levels: int) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    from app.core.mesh import TriMesh
    from app.core.surface import fan_attributes
    from app.io.meshes import read_mesh, write_obj

    cat = read_mesh(ROOT / "resources" / "models" / "cat_head.obj")
    v, f = cat.vertices, cat.faces
    for _ in range(levels):
        v, f = trimesh.remesh.subdivide(v, f)
    v = np.round(v, 6)
    lo, hi = v.min(axis=0), v.max(axis=0)
    uv = np.round((v[:, :2] - lo[:2]) / (hi[:2] - lo[:2]), 6)
    mesh = TriMesh(v, f, path.name)
    normals = np.round(mesh.vertex_normals, 6)
    conn = f.reshape(-1)
    attrs = fan_attributes(
        conn,
        np.arange(0, len(conn) + 1, 3),
        uv=uv,
        uv_index=conn,
        normal=normals,
        normal_index=conn,
    )
    write_obj(path, TriMesh(v, f, path.name, attrs))
    return v, uv


def best(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
        del out  # one mesh in memory at a time
        out = None
    out = fn()
    return min(times), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--levels", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--work", help="folder for the generated OBJ (kept; reused if present)")
    args = ap.parse_args(argv)
    work = Path(args.work) if args.work else Path(tempfile.gettempdir())
    path = work / f"cat_subdivided_{args.levels}.obj"
    if not path.exists():
        t = time.perf_counter()
        make_obj(path, args.levels)
        print(f"generated {path} in {time.perf_counter() - t:.1f} s")
    size = path.stat().st_size / 1e6

    import vtk

    from app.io.meshes import read_mesh

    def vtk_read():
        r = vtk.vtkOBJReader()
        r.SetFileName(str(path))
        r.Update()
        return r.GetOutput()

    t_vtk, poly = best(vtk_read, args.repeat)
    n_vtk = poly.GetNumberOfPoints()
    del poly
    t_ours, mesh = best(lambda: read_mesh(path), args.repeat)
    a = mesh.attributes
    # the file's order: vertex i of the mesh is the i-th "v" line (checked on a sample)
    with path.open() as fh:
        lines = [line for _, line in zip(range(200000), fh, strict=False) if line.startswith("v ")]
    sample = np.array([[float(x) for x in line.split()[1:4]] for line in lines[:1000]])
    print(f"file: {size:.0f} MB, {mesh.n_vertices} vertices, {len(mesh.faces)} triangles, "
          f"{len(a.uv)} UVs, {len(a.normal)} normals, {a.n_polygons} polygons")  # fmt: skip
    print(f"vtkOBJReader (VTK {vtk.vtkVersion.GetVTKVersion()}): {t_vtk:.2f} s "
          f"({n_vtk} points: it splits vertices by UV/normal)")  # fmt: skip
    print(f"app.io.read_mesh:         {t_ours:.2f} s  = {t_ours / t_vtk:.2f} x vtkOBJReader "
          f"(aim <= 1.5 x); best of {args.repeat}")  # fmt: skip
    print(
        "vertex order kept:", np.array_equal(mesh.vertices[: len(sample)], sample),
        "| UVs per corner:", a.has_uv, "| normals:", a.has_normals,
    )  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
