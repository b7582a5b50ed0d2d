"""A project: the base model, the target characters, and the expression library.

The project file references meshes (paths relative to the project file, so a project folder
can be moved) and holds the landmarks and the library itself, so one file is the whole
authoring state. That includes the landmark proposals still awaiting review
(:class:`app.model.proposals.Proposal`: detected, carried from picks or mirrored, with a
confidence), kept apart from the confirmed landmarks and never used for cloning; an entry
without proposals writes none, so such files are unchanged. A mesh that cannot be found is
reported as :class:`MissingMeshError`, naming the entry, so the application can ask the user
for the new location instead of failing.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from app.core.errors import DocumentError, InputError
from app.core.mesh import TriMesh
from app.model.capture.residuals import ResidualStore
from app.model.character import Character
from app.model.landmarks import (
    LANDMARKS_FORMAT,
    LANDMARKS_VERSION,
    LandmarkSet,
    landmarks_from_dict,
    landmarks_to_dict,
)
from app.model.library import Library, library_from_dict
from app.model.proposals import SOURCES, Proposal
from app.model.schema import PROJECT_FORMAT, PROJECT_VERSION, read_json, validate

_vec3 = {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}
_proposal = {
    "type": "object",
    "additionalProperties": False,
    "required": ["point", "confidence", "source"],
    "properties": {
        "point": _vec3,
        "triangle": {"type": "integer", "minimum": 0},
        "barycentric": _vec3,
        "confidence": {"type": "number", "minimum": 0, "maximum": 1},
        "source": {"enum": list(SOURCES)},
    },
    "dependentRequired": {"triangle": ["barycentric"], "barycentric": ["triangle"]},
}
_model_entry = {
    "type": "object",
    "additionalProperties": False,
    "required": ["name", "mesh", "landmarks"],
    "properties": {
        "name": {"type": "string", "minLength": 1},
        "mesh": {"type": "string"},
        "landmarks": {"type": "object"},
        "proposals": {"type": "object", "additionalProperties": _proposal},
        "cloned": {"type": "array", "items": {"type": "string", "minLength": 1}},
        "camera": {
            "type": "object",
            "additionalProperties": False,
            "required": ["position", "focal_point", "view_up"],
            "properties": {
                "position": _vec3,
                "focal_point": _vec3,
                "view_up": _vec3,
                "view_angle": {"type": "number", "exclusiveMinimum": 0, "maximum": 180},
            },
        },
    },
}
PROJECT_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "required": ["format", "version", "base", "targets", "library"],
    "properties": {
        "format": {"const": PROJECT_FORMAT},
        "version": {"type": "integer", "minimum": 1, "maximum": PROJECT_VERSION},
        "base": _model_entry,
        "targets": {"type": "array", "items": _model_entry},
        "library": {"type": "object"},
        "current_target": {"type": "integer", "minimum": 0},
        "residuals": {
            "type": "object",
            "additionalProperties": False,
            "required": ["file"],
            "properties": {"file": {"type": "string", "minLength": 1}},
        },
    },
}


class MissingMeshError(InputError):
    """A project entry's mesh file is not where the project says."""

    def __init__(self, source: str, json_path: str, mesh_path: Path):
        self.json_path = json_path
        self.mesh_path = mesh_path
        super().__init__(f"{source}: {json_path}: mesh file not found: {mesh_path}")


@dataclass
class ModelEntry:
    """One model of the project: its mesh (with the file it came from) and landmarks.

    Attributes
    ----------
    landmarks : LandmarkSet
        The confirmed landmarks: the only ones measures, rules and clones use.
    proposals : dict of code -> Proposal
        Suggestions awaiting the artist's review; never a code that is confirmed.
    """

    name: str
    mesh_path: Path
    mesh: TriMesh
    landmarks: LandmarkSet
    proposals: dict[str, Proposal] = field(default_factory=dict)
    #: Where the application's camera looked at this model when the project was saved
    #: (``position``, ``focal_point``, ``view_up`` in the mesh's coordinates, ``view_angle``
    #: in degrees), or ``None``: a view state, not an edit (no undo).
    camera: dict | None = None
    #: The expressions cloned onto this model when the project was saved: the application
    #: clones them again on open (the results depend only on the saved rules and landmarks).
    cloned: list[str] = field(default_factory=list)

    def character(self) -> Character:
        return Character(self.mesh, self.landmarks, self.name)


@dataclass
class Project:
    base: ModelEntry
    targets: list[ModelEntry] = field(default_factory=list)
    library: Library = field(default_factory=Library)
    path: Path | None = None
    current_target: int = 0
    residuals: ResidualStore = field(default_factory=ResidualStore)

    def to_dict(self, path: Path | None = None) -> dict:
        """The document; mesh paths are written relative to ``path`` (the project file)."""
        where = (path or self.path or Path.cwd() / "project.json").resolve().parent

        def entry(e: ModelEntry) -> dict:
            mesh = Path(os.path.relpath(e.mesh_path.resolve(), where))
            out = {
                "name": e.name,
                "mesh": mesh.as_posix(),
                "landmarks": landmarks_to_dict(e.landmarks, e.mesh_path.name),
            }
            if e.proposals:
                out["proposals"] = proposals_to_dict(e.proposals, e.landmarks.catalog)
            if e.cloned:
                out["cloned"] = list(e.cloned)
            if e.camera is not None:
                out["camera"] = {
                    k: ([float(x) for x in v] if k != "view_angle" else float(v))
                    for k, v in e.camera.items()
                }
            return out

        doc = {
            "format": PROJECT_FORMAT,
            "version": PROJECT_VERSION,
            "base": entry(self.base),
            "targets": [entry(t) for t in self.targets],
            "library": self.library.to_dict(),
            "current_target": self.current_target,
        }
        if self.residuals.names(self.library):
            doc["residuals"] = {
                "file": residuals_file(path or self.path or where / "project.json").name
            }
        return doc


def residuals_file(project_path: Path) -> Path:
    """Where a project keeps its captured per-vertex residuals: ``<project>.residuals.npz``."""
    p = Path(project_path)
    return p.with_name(p.stem + ".residuals.npz")


def proposals_to_dict(proposals: dict[str, Proposal], catalog) -> dict:
    """The ``proposals`` object of a project entry (catalog order)."""
    out = {}
    for code in catalog.codes:
        p = proposals.get(code)
        if p is None:
            continue
        sp = p.point
        row: dict = {"point": sp.point.tolist()}
        if sp.triangle is not None:
            row["triangle"] = sp.triangle
            row["barycentric"] = sp.barycentric.tolist()
        row["confidence"] = float(p.confidence)
        row["source"] = p.source
        out[code] = row
    return out


def proposals_from_dict(
    doc: dict, source: str, jpath: str, catalog, mesh: TriMesh, confirmed: LandmarkSet
) -> dict[str, Proposal]:
    """Build an entry's proposals (already structure-checked by :data:`PROJECT_SCHEMA`).

    The points are checked as landmarks are (catalog code, finite, triangle of ``mesh``,
    barycentric weights); a code that is also confirmed is refused.
    """
    if not doc:
        return {}
    as_landmarks = {
        "format": LANDMARKS_FORMAT,
        "version": LANDMARKS_VERSION,
        "landmarks": {
            c: {k: v for k, v in row.items() if k not in ("confidence", "source")}
            for c, row in doc.items()
        },
    }
    try:
        points = landmarks_from_dict(as_landmarks, source, catalog, mesh)
    except DocumentError as exc:
        raise DocumentError(source, jpath + exc.path[len("$.landmarks") :], exc.problem) from None
    out = {}
    for code in points:
        if code in confirmed:
            raise DocumentError(
                source, f"{jpath}.{code}", f"landmark {code!r} is both confirmed and proposed"
            )
        row = doc[code]
        out[code] = Proposal(code, points[code], float(row["confidence"]), row["source"])
    return out


def project_from_dict(
    doc, source: str, where: Path, read_mesh, catalog=None, relocated: dict | None = None
) -> Project:
    """Validate and build a project; ``read_mesh(path) -> TriMesh`` loads meshes.

    ``relocated`` maps a JSON path (``$.base.mesh``, ``$.targets[1].mesh``) to a new mesh
    location chosen by the user after a :class:`MissingMeshError`.
    """
    validate(doc, PROJECT_SCHEMA, source)
    relocated = relocated or {}
    if catalog is None:
        from app.model.catalog import default_catalog

        catalog = default_catalog()
    try:
        lib = library_from_dict(doc["library"], source, catalog)
    except DocumentError as exc:
        raise DocumentError(source, "$.library" + exc.path[1:], exc.problem) from None

    def entry(d: dict, jpath: str) -> ModelEntry:
        mesh_path = Path(relocated.get(jpath + ".mesh") or (where / d["mesh"]))
        if not mesh_path.exists():
            raise MissingMeshError(source, jpath + ".mesh", mesh_path)
        mesh = read_mesh(mesh_path)
        try:
            lms = landmarks_from_dict(d["landmarks"], source, catalog, mesh)
        except DocumentError as exc:
            raise DocumentError(source, jpath + ".landmarks" + exc.path[1:], exc.problem) from None
        props = proposals_from_dict(
            d.get("proposals", {}), source, jpath + ".proposals", catalog, mesh, lms
        )
        camera = d.get("camera")
        entry = ModelEntry(d["name"], mesh_path, mesh, lms, props, dict(camera) if camera else None)
        entry.cloned = [n for n in d.get("cloned", []) if n in lib.expression_names()]
        return entry

    base = entry(doc["base"], "$.base")
    targets = [entry(t, f"$.targets[{i}]") for i, t in enumerate(doc["targets"])]
    current = min(int(doc.get("current_target", 0)), max(len(targets) - 1, 0))
    residuals = ResidualStore()
    if "residuals" in doc:
        try:
            residuals = ResidualStore.load(where / doc["residuals"]["file"])
        except InputError as exc:
            raise DocumentError(source, "$.residuals.file", str(exc)) from None
    return Project(base, targets, lib, None, current, residuals)


def load_project(path, read_mesh=None, relocated: dict | None = None) -> Project:
    """Read a project file (meshes relative to it)."""
    if read_mesh is None:
        from app.io.meshes import read_mesh
    p = Path(path)
    doc = read_json(p, "project")
    proj = project_from_dict(doc, str(p), p.resolve().parent, read_mesh, relocated=relocated)
    proj.path = p
    return proj


def project_to_json(project: Project, path: Path | None = None) -> str:
    return json.dumps(project.to_dict(path), indent=1, allow_nan=False) + "\n"


def write_project(path, project: Project) -> None:
    """Write the project file atomically, its residuals file (if it keeps any) first."""
    from app.io.atomic import atomic_write_bytes, atomic_write_text

    p = Path(path)
    data = project.residuals.to_bytes(project.library)
    if data is not None:
        atomic_write_bytes(residuals_file(p), data)
    atomic_write_text(p, project_to_json(project, p))


def save_project(path, project: Project) -> None:
    """Write the project (:func:`write_project`) and remember its path."""
    write_project(path, project)
    project.path = Path(path)
