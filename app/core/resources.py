"""Where the bundled default content lives (located from the package, not the cwd)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RESOURCES = ROOT / "resources"
MODELS = RESOURCES / "models"
DEFAULT_LIBRARY = RESOURCES / "library" / "default_library.json"
DEFAULT_BASE_MESH = MODELS / "base_face.obj"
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
