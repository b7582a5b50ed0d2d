"""Morph-target weight animation added to a written GLB (a performance as a glTF animation).

The GLB writer (:func:`app.io.meshes.write_glb`) makes the mesh and its morph targets; this
module opens what it wrote with pygltflib and appends one animation: per mesh node whose
targets the track names, one ``weights`` channel whose sampler has the frame times as input
and, per key, one weight for every morph target of the mesh (in the mesh's target order;
targets the track does not name stay at 0). Nothing of the writer's output is changed but the
buffer's length, so it works on whatever that writer puts in the file.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from app.core.errors import InputError
from app.io.atomic import atomic_write_bytes

INTERPOLATIONS = ("LINEAR", "STEP")


def _target_names(doc, mesh_index: int) -> list[str]:
    mesh = doc.meshes[mesh_index]
    extras = mesh.extras or {}
    names = list(extras.get("targetNames") or [])
    if not names and mesh.primitives:
        names = list((mesh.primitives[0].extras or {}).get("targetNames") or [])
    return names


def add_weights_animation(
    glb: bytes,
    names: list[str],
    times: np.ndarray,
    weights: np.ndarray,
    interpolation: str = "LINEAR",
    name: str = "performance",
    fps: float | None = None,
) -> bytes:
    """GLB bytes with a morph-weight animation added.

    Parameters
    ----------
    glb : bytes
        A GLB with at least one mesh node whose mesh names its morph targets in
        ``extras.targetNames``.
    names : list of str
        The track's shapes, one a column of ``weights``; each must be a target name.
    times : (frames,) float
        Seconds, strictly increasing.
    weights : (frames, len(names)) float
    interpolation : "LINEAR" or "STEP"
    fps : float, optional
        The track's frame rate, kept in the animation's ``extras.fps`` (glTF animates in
        seconds; an importer that counts frames, like Blender's, can set its rate from it).

    Returns
    -------
    bytes
    """
    import pygltflib as g

    times = np.asarray(times, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    if interpolation not in INTERPOLATIONS:
        raise InputError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}")
    if times.ndim != 1 or len(times) == 0:
        raise InputError("an animation needs at least one frame")
    if weights.shape != (len(times), len(names)):
        raise InputError(f"weights must be ({len(times)}, {len(names)}), got {weights.shape}")
    if not (np.all(np.isfinite(times)) and np.all(np.isfinite(weights))):
        raise InputError("the animation's times and weights must be finite")
    if np.any(np.diff(times) <= 0):
        raise InputError("the animation's times must be strictly increasing")
    doc = g.GLTF2.load_from_bytes(glb)
    blob = bytearray(doc.binary_blob() or b"")
    channels, samplers = [], []
    t32 = times.astype(np.float32)
    if len(t32) > 1 and np.any(np.diff(t32) <= 0):
        raise InputError("the animation's frames are closer than float32 time resolution")

    def add(array: np.ndarray, kind: str, bounds: bool) -> int:
        data = np.ascontiguousarray(array, dtype=np.float32).tobytes()
        blob.extend(b"\0" * (-len(blob) % 4))
        doc.bufferViews.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data)))
        blob.extend(data)
        acc = g.Accessor(
            bufferView=len(doc.bufferViews) - 1,
            byteOffset=0,
            componentType=g.FLOAT,
            count=int(array.shape[0]),
            type=kind,
        )
        if bounds:
            acc.min = [float(array.min())]
            acc.max = [float(array.max())]
        doc.accessors.append(acc)
        return len(doc.accessors) - 1

    time_acc = None
    found: set[str] = set()
    for node_index, node in enumerate(doc.nodes):
        if node.mesh is None:
            continue
        targets = _target_names(doc, node.mesh)
        if not targets:
            continue
        index = {n: i for i, n in enumerate(targets)}
        cols = [(j, index[n]) for j, n in enumerate(names) if n in index]
        if not cols:
            continue
        found |= {names[j] for j, _ in cols}
        keyed = np.zeros((len(times), len(targets)), dtype=np.float32)
        for j, k in cols:
            keyed[:, k] = weights[:, j]
        if time_acc is None:
            time_acc = add(t32, g.SCALAR, bounds=True)
        out_acc = add(keyed.reshape(-1), g.SCALAR, bounds=False)
        samplers.append(
            g.AnimationSampler(input=time_acc, output=out_acc, interpolation=interpolation)
        )
        channels.append(
            g.AnimationChannel(
                sampler=len(samplers) - 1,
                target=g.AnimationChannelTarget(node=node_index, path="weights"),
            )
        )
    missing = [n for n in names if n not in found]
    if missing:
        raise InputError(f"the GLB has no morph target named {', '.join(missing)}")
    if not channels:
        raise InputError("the track names no shape")
    anim = g.Animation(name=name, channels=channels, samplers=samplers)
    if fps is not None:
        anim.extras = {"fps": float(fps)}
    doc.animations.append(anim)
    doc.buffers[0].byteLength = len(blob)
    doc.set_binary_blob(bytes(blob))
    return b"".join(doc.save_to_bytes())


def animate_glb_file(
    path: str | os.PathLike,
    names: list[str],
    times: np.ndarray,
    weights: np.ndarray,
    interpolation: str = "LINEAR",
    name: str = "performance",
    fps: float | None = None,
) -> None:
    """Add the animation (:func:`add_weights_animation`) to the GLB at ``path``, in place and
    atomically (the file is whole before or after, never half-written)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read it ({exc.strerror or exc})") from None
    atomic_write_bytes(
        p, add_weights_animation(data, names, times, weights, interpolation, name, fps)
    )
