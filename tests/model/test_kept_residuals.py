"""The per-vertex residuals a project keeps beside its rules."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from app.core.errors import DocumentError, InputError
from app.model.capture import ResidualField, ResidualStore, landmarks_in_frame, zones_key
from app.model.project import ModelEntry, Project, load_project, residuals_file, save_project

from ..conftest import DATA, read_obj


def _store(lib, base_char, names):
    store = ResidualStore()
    rng = np.random.default_rng(3)
    for n in names:
        pts = rng.normal(size=(20, 3))
        store.add(lib.expression(n), ResidualField(pts, 0.01 * pts), landmarks_in_frame(base_char))
    return store


def test_a_residual_follows_its_zones_not_its_name(small_library, base):
    lib = small_library
    store = _store(lib, base, ["smile"])
    smile = lib.expression("smile")
    assert store.names(lib) == ["smile"]
    renamed = dataclasses.replace(smile, name="grin")
    assert zones_key(renamed) == zones_key(smile) and store.of(renamed) is not None
    edited = dataclasses.replace(smile, zones=smile.zones[:-1])
    assert store.of(edited) is None
    assert store.of(dataclasses.replace(smile, steps=smile.steps + 1)) is None
    # on the base itself the landmark mapping is the identity: the field comes back as it is
    disp = store.displacement(smile, base)
    assert disp.shape == base.mesh.vertices.shape
    assert store.displacement(lib.expression("jaw_open"), base) is None


def test_the_project_saves_and_reads_its_residuals_beside_it(small_library, base, tmp_path):
    mesh_path = tmp_path / "face.obj"
    mesh_path.write_text((DATA / "mediapipe_canonical_face_model.obj").read_text())
    entry = ModelEntry("base", mesh_path, read_obj(mesh_path), base.landmarks)
    proj = Project(
        entry, [], small_library, None, 0, _store(small_library, base, ["smile", "jaw_open"])
    )
    path = tmp_path / "p.json"
    save_project(path, proj)
    doc = json.loads(path.read_text())
    assert doc["residuals"] == {"file": "p.residuals.npz"}
    back = load_project(path)
    assert back.residuals.names(back.library) == ["smile", "jaw_open"]
    for n in ("smile", "jaw_open"):
        a = back.residuals.of(back.library.expression(n))
        b = proj.residuals.of(small_library.expression(n))
        np.testing.assert_array_equal(a.field.vectors, b.field.vectors)
        assert a.landmarks.keys() == b.landmarks.keys()

    # nothing to keep: no file, no key (a project without captures is unchanged)
    plain = Project(entry, [], small_library, None, 0)
    save_project(tmp_path / "q.json", plain)
    assert "residuals" not in json.loads((tmp_path / "q.json").read_text())
    assert not residuals_file(tmp_path / "q.json").exists()

    # a lost or foreign residuals file is an error naming the field and the file
    residuals_file(path).unlink()
    with pytest.raises(DocumentError, match=r"\$\.residuals\.file.*p\.residuals\.npz"):
        load_project(path)
    np.savez(residuals_file(path), format=np.array("something else"))
    with pytest.raises(InputError, match="not a residuals file"):
        load_project(path)
    good = proj.residuals.to_bytes(small_library)
    residuals_file(path).write_bytes(good[: len(good) // 2])  # a save cut short elsewhere
    with pytest.raises(InputError, match="cannot read the residuals"):
        load_project(path)
