"""USD export: the neutral mesh with its polygons, UVs, normals and materials, and one
``UsdSkelBlendShape`` per expression, under a ``SkelRoot`` with a one-joint skeleton whose
animation names the blend shapes (what UsdSkel needs to apply them).

Written with Pixar's ``usd-core`` (``pxr``); ``.usda`` is text, ``.usdc`` (and ``.usd``)
crate. Textures are copied beside the file and referenced by relative path.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from app.core.errors import MeshError
from app.core.mesh import TriMesh

SUFFIXES = (".usda", ".usdc", ".usd")


def _identifier(name: str, taken: set[str]) -> str:
    from pxr import Tf

    base = Tf.MakeValidIdentifier(name) or "shape"
    out, k = base, 1
    while out in taken:
        out = f"{base}_{k}"
        k += 1
    taken.add(out)
    return out


def build_stage(
    path: Path, mesh: TriMesh, shapes: list[tuple[str, np.ndarray]], stem: str | None = None
):
    """A new ``Usd.Stage`` at ``path`` (not saved) holding ``mesh`` and its blend shapes;
    also returns the images to write beside it as (bytes, file name), named after ``stem``
    (default: the file's)."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    taken: set[str] = set()
    root_name = _identifier(Path(mesh.name).stem or "mesh", taken)
    root = UsdSkel.Root.Define(stage, f"/{root_name}")
    stage.SetDefaultPrim(root.GetPrim())
    UsdGeom.ModelAPI.Apply(root.GetPrim())
    Usd.ModelAPI(root.GetPrim()).SetKind("component")

    # one joint at the origin: UsdSkel applies blend shapes through a skeleton binding
    skel = UsdSkel.Skeleton.Define(stage, root.GetPath().AppendChild("Skel"))
    skel.CreateJointsAttr(Vt.TokenArray(["root"]))
    identity = Gf.Matrix4d(1.0)
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([identity]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([identity]))

    a = mesh.attributes
    geom = UsdGeom.Mesh.Define(stage, root.GetPath().AppendChild("Mesh"))
    points = mesh.vertices.astype(np.float32)
    geom.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
    geom.CreateExtentAttr(
        Vt.Vec3fArray(
            [Gf.Vec3f(*points.min(axis=0).tolist()), Gf.Vec3f(*points.max(axis=0).tolist())]
        )
    )
    if a is not None:
        counts, indices = a.sizes, a.corner_vertex
    else:
        counts, indices = np.full(len(mesh.faces), 3), mesh.faces.reshape(-1)
    geom.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(counts.astype(np.int32)))
    geom.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(indices.astype(np.int32)))
    geom.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    geom.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    api = UsdGeom.PrimvarsAPI(geom)
    if a is not None and a.has_uv:
        assert a.uv is not None and a.uv_index is not None
        st = api.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
        st.Set(Vt.Vec2fArray.FromNumpy(a.uv.astype(np.float32)))
        st.SetIndices(Vt.IntArray.FromNumpy(np.maximum(a.uv_index, 0).astype(np.int32)))
    if a is not None and a.has_normals:
        corner_n = a.corner_normal()
        assert corner_n is not None
        fallback = mesh.vertex_normals[a.corner_vertex]
        missing = ~np.isfinite(corner_n).all(axis=1)
        corner_n[missing] = fallback[missing]
        length = np.linalg.norm(corner_n, axis=1, keepdims=True)
        corner_n = corner_n / np.where(length > 0, length, 1.0)
        geom.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(corner_n.astype(np.float32)))
        geom.SetNormalsInterpolation(UsdGeom.Tokens.faceVarying)

    images: list[tuple[bytes, str]] = []
    if a is not None and a.materials and a.polygon_material is not None:
        images = _materials(stage, root.GetPath(), geom, a, stem or path.stem)

    binding = UsdSkel.BindingAPI.Apply(geom.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    binding.CreateJointsAttr(Vt.TokenArray(["root"]))
    binding.CreateJointIndicesPrimvar(constant=True, elementSize=1).Set(Vt.IntArray([0]))
    binding.CreateJointWeightsPrimvar(constant=True, elementSize=1).Set(Vt.FloatArray([1.0]))
    binding.CreateGeomBindTransformAttr(identity)

    names: list[str] = []
    targets = []
    for name, moved in shapes:
        prim_name = _identifier(name, taken)
        delta = (np.asarray(moved, dtype=np.float64) - mesh.vertices).astype(np.float32)
        moving = np.flatnonzero(np.any(delta != 0, axis=1))
        shape = UsdSkel.BlendShape.Define(stage, geom.GetPath().AppendChild(prim_name))
        shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(delta[moving])))
        shape.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(moving.astype(np.int32)))
        if prim_name != name:
            shape.GetPrim().SetDisplayName(name)
        names.append(prim_name)
        targets.append(shape.GetPath())
    binding.CreateBlendShapesAttr(Vt.TokenArray(names))
    binding.CreateBlendShapeTargetsRel().SetTargets(targets)

    anim = UsdSkel.Animation.Define(stage, skel.GetPath().AppendChild("Anim"))
    anim.CreateJointsAttr(Vt.TokenArray(["root"]))
    anim.CreateTranslationsAttr(Vt.Vec3fArray([Gf.Vec3f(0, 0, 0)]))
    anim.CreateRotationsAttr(Vt.QuatfArray([Gf.Quatf(1, 0, 0, 0)]))
    anim.CreateScalesAttr(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)]))
    anim.CreateBlendShapesAttr(Vt.TokenArray(names))
    anim.CreateBlendShapeWeightsAttr(Vt.FloatArray([0.0] * len(names)))
    skel_binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())
    skel_binding.CreateAnimationSourceRel().SetTargets([anim.GetPath()])
    return stage, images


def _materials(stage, root_path, geom, a, stem: str) -> list[tuple[bytes, str]]:
    from pxr import Sdf, UsdGeom, UsdShade

    scope = UsdGeom.Scope.Define(stage, root_path.AppendChild("Materials"))
    images: list[tuple[bytes, str]] = []
    taken: set[str] = set()
    used = sorted(set(a.polygon_material.tolist()) - {-1})
    bound = []
    for m in used:
        mat = a.materials[m]
        prim_name = _identifier(mat.name, taken)
        material = UsdShade.Material.Define(stage, scope.GetPath().AppendChild(prim_name))
        shader = UsdShade.Shader.Define(stage, material.GetPath().AppendChild("Surface"))
        shader.CreateIdAttr("UsdPreviewSurface")
        shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(1.0)
        shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(0.0)
        r, g, b, alpha = (float(c) for c in mat.base_color)
        image = mat.image() if a.has_uv else None
        if image is not None:
            ext = ".jpg" if image[1] == "image/jpeg" else ".png"
            file_name = f"{stem}_{prim_name}{ext}"
            images.append((image[0], file_name))
            reader = UsdShade.Shader.Define(stage, material.GetPath().AppendChild("stReader"))
            reader.CreateIdAttr("UsdPrimvarReader_float2")
            reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
            tex = UsdShade.Shader.Define(stage, material.GetPath().AppendChild("BaseColor"))
            tex.CreateIdAttr("UsdUVTexture")
            tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(f"./{file_name}"))
            tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
            tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
                reader.ConnectableAPI(), "result"
            )
            tex.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set((r, g, b, alpha))
            rgb = tex.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
            shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(rgb)
        else:
            shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set((r, g, b))
        if alpha < 1.0:
            shader.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(alpha)
        material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        bound.append((m, material))
    if len(bound) == 1 and (a.polygon_material == bound[0][0]).all():
        UsdShade.MaterialBindingAPI.Apply(geom.GetPrim()).Bind(bound[0][1])
    else:
        UsdShade.MaterialBindingAPI.Apply(geom.GetPrim())
        for m, material in bound:
            faces = np.flatnonzero(a.polygon_material == m).astype(np.int32)
            subset = UsdGeom.Subset.CreateGeomSubset(
                geom, material.GetPrim().GetName(), UsdGeom.Tokens.face, faces.tolist(),
                UsdShade.Tokens.materialBind, UsdGeom.Tokens.nonOverlapping,
            )  # fmt: skip
            UsdShade.MaterialBindingAPI.Apply(subset.GetPrim()).Bind(material)
    return images


def write_usd(path: str | os.PathLike, mesh: TriMesh, shapes: list[tuple[str, np.ndarray]]):
    """Write ``mesh`` with one blend shape per ``(name, positions)`` as USD, atomically.

    Raises
    ------
    MeshError
        Wrong suffix, a shape of the wrong size or not finite, or the file cannot be written.
    """
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise MeshError(f"{path.name}: a USD file must end in {', '.join(SUFFIXES)}")
    seen = set()
    for name, moved in shapes:
        moved = np.asarray(moved)
        if moved.shape != mesh.vertices.shape or not np.isfinite(moved).all():
            raise MeshError(f"{path.name}: shape {name!r} is not finite positions of every vertex")
        if name in seen:
            raise MeshError(f"{path.name}: shape name {name!r} is used twice")
        seen.add(name)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
        os.close(fd)
        os.unlink(tmp)  # USD creates the layer itself
        stage, images = build_stage(Path(tmp), mesh, shapes, path.stem)
        stage.GetRootLayer().Save()
        del stage
        for data, file_name in images:
            (path.parent / file_name).write_bytes(data)
        os.replace(tmp, path)
    except OSError as err:
        raise MeshError(f"{path}: cannot write ({err.strerror or err})") from None


def read_usd_shapes(path: str | os.PathLike):
    """The points, polygons, UVs and blend shapes of a file :func:`write_usd` wrote:
    ``(points (n, 3), counts, indices, st or None, [(name, point indices, offsets)])``."""
    from pxr import Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.Open(str(path))
    geom = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    points = np.asarray(geom.GetPointsAttr().Get(), dtype=np.float32)
    counts = np.asarray(geom.GetFaceVertexCountsAttr().Get())
    indices = np.asarray(geom.GetFaceVertexIndicesAttr().Get())
    st = UsdGeom.PrimvarsAPI(geom).GetPrimvar("st")
    uv = np.asarray(st.ComputeFlattened(), dtype=np.float32) if st else None
    binding = UsdSkel.BindingAPI(geom.GetPrim())
    names = list(binding.GetBlendShapesAttr().Get() or [])
    out = []
    for name, target in zip(names, binding.GetBlendShapeTargetsRel().GetTargets(), strict=True):
        shape = UsdSkel.BlendShape(stage.GetPrimAtPath(target))
        shown = shape.GetPrim().GetDisplayName() or name
        out.append(
            (
                shown,
                np.asarray(shape.GetPointIndicesAttr().Get(), dtype=np.int64),
                np.asarray(shape.GetOffsetsAttr().Get(), dtype=np.float32),
            )
        )
    return points, counts, indices, uv, out
