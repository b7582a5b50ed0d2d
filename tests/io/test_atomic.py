import os

import pytest

from app.core.errors import InputError, MeshError
from app.core.mesh import TriMesh
from app.io import atomic, meshes
from app.io.atomic import atomic_write_bytes, atomic_write_text, atomic_writer
from tests.io.helpers import grid_mesh


def _leftovers(directory):
    return sorted(p.name for p in directory.iterdir() if p.name.endswith(".tmp"))


def test_writes_and_creates_parent_folders(tmp_path):
    target = tmp_path / "a" / "b" / "out.txt"
    atomic_write_text(target, "héllo\nworld\n")
    assert target.read_bytes() == "héllo\nworld\n".encode()
    atomic_write_bytes(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert _leftovers(target.parent) == []


def test_new_file_gets_normal_permissions_and_replaced_file_keeps_its_mode(tmp_path):
    if not hasattr(os, "fchmod"):
        pytest.skip("no POSIX modes")
    fresh = tmp_path / "fresh.bin"
    atomic_write_bytes(fresh, b"x")
    assert fresh.stat().st_mode & 0o777 == 0o666 & ~atomic._UMASK  # not mkstemp's 0600
    old = tmp_path / "old.bin"
    old.write_bytes(b"old")
    old.chmod(0o640)
    atomic_write_bytes(old, b"new")
    assert old.stat().st_mode & 0o777 == 0o640


def test_exception_inside_the_block_keeps_old_file_and_leaves_no_temp(tmp_path):
    target = tmp_path / "keep.txt"
    target.write_text("old content")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_writer(target, text=True) as handle:
            handle.write("half of the new")
            raise RuntimeError("boom")
    assert target.read_text() == "old content"
    assert _leftovers(tmp_path) == []


def test_failing_fsync_is_an_input_error_naming_the_file(tmp_path, monkeypatch):
    target = tmp_path / "keep.bin"
    target.write_bytes(b"old")

    def broken_fsync(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", broken_fsync)
    with pytest.raises(InputError) as info:
        atomic_write_bytes(target, b"new data")
    assert str(target) in str(info.value) and "No space left" in str(info.value)
    assert "\n" not in str(info.value)
    assert target.read_bytes() == b"old"
    assert _leftovers(tmp_path) == []


def test_failing_rename_keeps_old_file(tmp_path, monkeypatch):
    target = tmp_path / "keep.bin"
    target.write_bytes(b"old")

    def broken_replace(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(atomic.os, "replace", broken_replace)
    with pytest.raises(InputError, match="Permission denied"):
        atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"old"
    assert _leftovers(tmp_path) == []


def test_target_that_is_a_folder_is_an_input_error(tmp_path):
    folder = tmp_path / "taken.obj"
    folder.mkdir()
    with pytest.raises(InputError) as info:
        atomic_write_text(folder, "x")
    assert "taken.obj" in str(info.value)
    assert _leftovers(tmp_path) == []


def test_unwritable_parent_is_an_input_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(InputError) as info:
        atomic_write_text(blocker / "sub" / "out.txt", "x")
    assert "out.txt" in str(info.value)


def test_mesh_writer_failing_midway_keeps_old_file(tmp_path, monkeypatch):
    # The disk fills up after half of the new OBJ is written: the previous export must survive
    # untouched and no temporary file may stay behind.
    target = tmp_path / "face.obj"
    target.write_text("previous export\n")
    mesh = TriMesh(*grid_mesh(8, 8), name="grid")
    real_open = open
    written = []

    class HalfDisk:
        def __init__(self, handle):
            self.handle = handle

        def write(self, text):
            self.handle.write(text[: len(text) // 2])
            self.handle.flush()
            written.append(os.fstat(self.handle.fileno()).st_size)
            raise OSError(28, "No space left on device")

        def __getattr__(self, name):
            return getattr(self.handle, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.handle.close()

    monkeypatch.setattr(atomic, "open", lambda *a, **k: HalfDisk(real_open(*a, **k)), raising=False)
    with pytest.raises(MeshError) as info:
        meshes.write_obj(target, mesh)
    assert written and written[0] > 0  # something really was written before the failure
    assert "face.obj" in str(info.value) and "No space left" in str(info.value)
    assert target.read_text() == "previous export\n"
    assert _leftovers(tmp_path) == []


def test_mesh_writer_os_error_is_a_mesh_error(tmp_path, monkeypatch):
    target = tmp_path / "face.ply"
    target.write_bytes(b"previous")
    monkeypatch.setattr(atomic.os, "fsync", lambda fd: (_ for _ in ()).throw(OSError(5, "I/O")))
    with pytest.raises(MeshError, match="face.ply"):
        meshes.write_ply(target, TriMesh(*grid_mesh(), name="grid"))
    assert target.read_bytes() == b"previous"
    assert _leftovers(tmp_path) == []
