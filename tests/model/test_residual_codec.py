"""One codec for both residual files (app.model.capture.residuals): a capture's
``<library>.residuals.npz`` (by name) and a project's store (by zones)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.core.errors import InputError
from app.jobs import clone_to_target
from app.model.capture import (
    RESIDUAL_FORMAT,
    STORE_FORMAT,
    CaptureResiduals,
    ResidualField,
    ResidualStore,
    landmarks_in_frame,
    load_residuals,
    read_residuals,
    save_residuals,
)
from app.model.cloning import record_library


def _fields(names):
    rng = np.random.default_rng(7)
    out = {}
    for n in names:
        pts = rng.normal(size=(25, 3))
        out[n] = ResidualField(pts, 0.01 * pts)
    return out


def test_both_kinds_round_trip_through_the_one_codec(small_library, base, tmp_path):
    lib = small_library
    fields = _fields(["smile", "jaw_open"])
    lms = landmarks_in_frame(base)

    capture = tmp_path / "lib.residuals.npz"
    save_residuals(capture, base, fields)
    store = ResidualStore()
    for n, f in fields.items():
        store.add(lib.expression(n), f, lms)
    project = tmp_path / "p.residuals.npz"
    project.write_bytes(store.to_bytes(lib))

    with np.load(capture) as z:
        assert str(z["format"]) == RESIDUAL_FORMAT
    with np.load(project) as z:
        assert str(z["format"]) == STORE_FORMAT

    a = read_residuals(capture)
    b = read_residuals(project)
    assert isinstance(a, CaptureResiduals) and isinstance(b, ResidualStore)
    got_lms, got_fields = load_residuals(capture)  # still reads as (landmarks, fields)
    assert got_lms.keys() == lms.keys() and got_fields.keys() == fields.keys()
    for kind in (a, b):
        assert kind.names(lib) == ["smile", "jaw_open"]
        for n, f in fields.items():
            kept = kind.of(lib.expression(n))
            np.testing.assert_array_equal(kept.field.points, f.points)
            np.testing.assert_array_equal(kept.field.vectors, f.vectors)
            for c in lms:
                np.testing.assert_array_equal(kept.landmarks[c], lms[c])
        assert kind.of(lib.expression("brow_up_r")) is None
    # written again, the same arrays (the files stay what they were)
    again = tmp_path / "again.npz"
    again.write_bytes(a.to_bytes())
    with np.load(capture) as z1, np.load(again) as z2:
        assert list(z1) == list(z2)
        for k in z1:
            np.testing.assert_array_equal(z1[k], z2[k])
    assert ResidualStore.load(project).to_bytes(lib) is not None

    # one interface: the same displacement from either kind, by name or by zones
    smile = lib.expression("smile")
    np.testing.assert_array_equal(a.displacement(smile, base), b.displacement(smile, base))
    grin = dataclasses.replace(smile, name="grin")
    assert a.displacement(grin, base) is None and b.displacement(grin, base) is not None
    recorded, _ = record_library(lib, base)  # the same zones, proportions recorded
    res_a = clone_to_target(recorded, base, ["smile", "brow_up_r"], residuals=a)
    res_b = clone_to_target(recorded, base, ["smile", "brow_up_r"], residuals=b)
    assert [c.residual for c in res_a.clones] == [True, False]
    np.testing.assert_array_equal(res_a.clones[0].vertices, res_b.clones[0].vertices)

    # each loader keeps to its own kind
    with pytest.raises(InputError, match="not a capture residual file"):
        load_residuals(project)
    with pytest.raises(InputError, match="not a residuals file of a project"):
        ResidualStore.load(capture)
    np.savez(tmp_path / "x.npz", format=np.array("something else"))
    with pytest.raises(InputError, match="not a residuals file"):
        read_residuals(tmp_path / "x.npz")
