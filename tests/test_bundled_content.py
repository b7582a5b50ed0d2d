"""Bundled content is what its build scripts make today.

Each generated file under ``resources/`` that is cheap to rebuild is rebuilt here from its
source into a temporary folder and compared with the shipped one: when one of these tests
fails, the code that makes the file changed and the file was not regenerated (the message says
with which command). Not rebuilt here: ``resources/blendshapes/ict_captured_library.json`` (a
capture of the full ICT set, minutes, from data outside the repository: see
``docs/capture/make_evidence.py``).
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import math
import shlex
from pathlib import Path

import numpy as np
import pytest

from app.core.resources import RESOURCES, ROOT
from app.io.meshes import read_mesh

TOOLS = ROOT / "tools"


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(f"_tool_{name}", TOOLS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _quietly(fn, *args, **kwargs):
    with contextlib.redirect_stdout(io.StringIO()):
        return fn(*args, **kwargs)


def _differences(made, shipped, path="$", tol=1e-9) -> list[str]:
    """Where two JSON values differ (numbers within ``tol``, relative to their size)."""
    if isinstance(made, dict) and isinstance(shipped, dict):
        out = [f"{path}.{k}: only in one" for k in sorted(set(made) ^ set(shipped))]
        for k in sorted(set(made) & set(shipped)):
            out += _differences(made[k], shipped[k], f"{path}.{k}", tol)
        return out
    if isinstance(made, list) and isinstance(shipped, list):
        if len(made) != len(shipped):
            return [f"{path}: {len(made)} items, shipped {len(shipped)}"]
        return [d for i, (a, b) in enumerate(zip(made, shipped, strict=True))
                for d in _differences(a, b, f"{path}[{i}]", tol)]  # fmt: skip
    numbers = (int, float)
    if isinstance(made, numbers) and isinstance(shipped, numbers) and not isinstance(made, bool):
        if math.isclose(made, shipped, rel_tol=tol, abs_tol=tol):
            return []
        return [f"{path}: {made!r}, shipped {shipped!r}"]
    return [] if made == shipped else [f"{path}: {made!r}, shipped {shipped!r}"]


def _same_json(made: Path, shipped: Path, command: str) -> None:
    diffs = _differences(json.loads(made.read_text()), json.loads(shipped.read_text()))
    assert not diffs, (
        f"{shipped.relative_to(ROOT)} is stale ({len(diffs)} differences, first: {diffs[0]}); "
        f"rebuild it with: {command}"
    )


def _same_mesh(made: Path, shipped: Path, command: str) -> None:
    a, b = read_mesh(made), read_mesh(shipped)
    fresh = (
        a.vertices.shape == b.vertices.shape
        and np.array_equal(a.faces, b.faces)
        and np.allclose(a.vertices, b.vertices, rtol=0, atol=1e-9 * b.bbox_diagonal)
    )
    assert fresh, f"{shipped.relative_to(ROOT)} is stale; rebuild it with: {command}"


def test_the_comparison_finds_a_changed_number():
    assert _differences({"a": [1.0, 2.0]}, {"a": [1.0, 2.0 + 1e-12]}) == []
    assert _differences({"a": [1.0, 2.0]}, {"a": [1.0, 2.001]}) == ["$.a[1]: 2.0, shipped 2.001"]
    assert _differences({"a": 1}, {"b": 1}) == ["$.a: only in one", "$.b: only in one"]


def test_the_default_library_is_what_its_build_script_makes(tmp_path):
    out = tmp_path / "default_library.json"
    _quietly(_tool("build_default_library").main, out=out)
    _same_json(out, RESOURCES / "library" / "default_library.json",
               "python tools/build_default_library.py")  # fmt: skip


def test_the_base_face_is_what_its_build_script_makes(tmp_path):
    source = ROOT / "tests" / "data" / "meshes" / "mediapipe_canonical_face_model.obj"
    landmarks = RESOURCES / "models" / "source" / "mediapipe_face.landmarks.json"
    mesh, lms = tmp_path / "base_face.obj", tmp_path / "base_face.landmarks.json"
    _quietly(_tool("build_base_face").build, source, landmarks, mesh, lms)
    command = "python tools/build_base_face.py (resources/models/README.md)"
    _same_mesh(mesh, RESOURCES / "models" / "base_face.obj", command)
    _same_json(lms, RESOURCES / "models" / "base_face.landmarks.json", command)


@pytest.mark.parametrize("name", ["cat_head", "suzanne", "lee_perry_smith"])
def test_each_opened_character_is_what_open_features_makes(tmp_path, name):
    tool = _tool("open_features")
    argv = list(tool.SHIPPED[name])
    shipped = ROOT / argv[argv.index("--out") + 1]
    argv[argv.index("--out") + 1] = str(tmp_path / shipped.name)
    argv[:2] = [str(ROOT / a) for a in argv[:2]]
    _quietly(tool.main, argv)
    command = "python tools/open_features.py " + shlex.join(tool.SHIPPED[name])
    _same_mesh(tmp_path / shipped.name, shipped, command)
    beside = shipped.with_name(shipped.stem + ".landmarks.json")
    _same_json(tmp_path / beside.name, beside, command)


def test_the_models_readme_gives_the_same_opening_commands():
    text = " ".join((RESOURCES / "models" / "README.md").read_text().replace("\\\n", " ").split())
    for name, argv in _tool("open_features").SHIPPED.items():
        assert "python tools/open_features.py " + " ".join(argv) in text, name


def test_the_arkit_library_was_built_from_today_s_inputs():
    # Capturing 31 shapes takes minutes: the build records the hashes of everything it reads
    # (the ICT GLB, the landmarks, the measures, its own code and the mirror's) and the
    # capture options; any change makes the shipped library stale.
    tool = _tool("build_arkit_library")
    stale = tool.check()
    assert not stale, (
        f"resources/library/arkit_library.json is stale ({', '.join(stale)} changed); "
        "rebuild it with: python tools/build_arkit_library.py"
    )


def test_the_arkit_library_has_arkit_s_52_names_and_mirror_image_pairs():
    from app.model.arkit import ARKIT_NAMES, pairs
    from app.model.library import load_library
    from app.model.mirror import mirror_expression

    lib = load_library(RESOURCES / "library" / "arkit_library.json")
    assert tuple(lib.expression_names()) == ARKIT_NAMES
    for left, right in pairs():
        mirrored = mirror_expression(lib.expression(left), lib).expression
        assert lib.expression(right).zones == mirrored.zones, right
        assert lib.expression(right).steps == mirrored.steps, right
    assert lib.expression("tongueOut").zones == ()
