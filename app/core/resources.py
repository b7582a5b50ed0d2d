"""Where the bundled default content lives (located from the package, not the cwd)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESOURCES = ROOT / "resources"
MODELS = RESOURCES / "models"
DEFAULT_LIBRARY = RESOURCES / "library" / "default_library.json"
DEFAULT_BASE_MESH = MODELS / "base_face.obj"
ARKIT_LIBRARY = RESOURCES / "library" / "arkit_library.json"
ICT_LIBRARY = RESOURCES / "blendshapes" / "ict_captured_library.json"
#: The bundled libraries by the name ``--library NAME`` and the application's menu use.
BUNDLED_LIBRARIES = {"default": DEFAULT_LIBRARY, "arkit": ARKIT_LIBRARY, "ict": ICT_LIBRARY}
# Bundled characters the expressions are cloned onto by default (mesh stem names).
DEFAULT_TARGETS = ("lee_perry_smith", "suzanne", "cat_head")


def landmarks_beside(mesh_path) -> Path:
    """The conventional landmark file of a mesh: ``<stem>.landmarks.json`` beside it."""
    p = Path(mesh_path)
    return p.with_name(p.stem + ".landmarks.json")


def default_target_meshes() -> list[Path]:
    """The bundled target meshes that exist (with their landmark files)."""
    out = []
    for stem in DEFAULT_TARGETS:
        for ext in (".obj", ".ply", ".glb"):
            p = MODELS / (stem + ext)
            if p.exists() and landmarks_beside(p).exists():
                out.append(p)
                break
    return out


def library_path(name_or_path) -> Path:
    """A library file: a bundled library's name (:data:`BUNDLED_LIBRARIES`) or a path (a file
    that exists wins over a bundled name)."""
    p = Path(name_or_path)
    if not p.exists() and str(name_or_path) in BUNDLED_LIBRARIES:
        return BUNDLED_LIBRARIES[str(name_or_path)]
    return p
