"""What Blender makes of an animated GLB the tool wrote (run inside Blender 3.4+):

    blender -b --factory-startup --python tools/blender_check_animation.py -- FILE.glb [OUT.json]

Imports the file with Blender's own glTF importer and prints (and writes, with OUT.json) one
JSON document: per mesh object its vertex count, shape keys (name, largest offset from the
basis, whether it moves the mesh), and per action its frame range, scene frame rate, and per
shape-key F-curve its key count and the range of values it takes over the action (sampled at
every frame), so a reader sees every shape key named, moving, and animated.
"""

import json
import sys

import numpy as np

if not hasattr(np, "bool"):  # Blender 3.4's glTF importer still uses np.bool
    np.bool = bool

import bpy  # noqa: E402

argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
if not argv:
    raise SystemExit("usage: blender -b --python blender_check_animation.py -- FILE.glb [OUT]")
path = argv[0]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene


def _track_fps(glb_path):
    """The frame rate the tool records in ``animations[*].extras.fps`` (None if absent)."""
    import struct

    with open(glb_path, "rb") as f:
        data = f.read()
    length = struct.unpack_from("<I", data, 12)[0]
    gltf = json.loads(data[20 : 20 + length])
    for a in gltf.get("animations", []):
        fps = (a.get("extras") or {}).get("fps")
        if fps:
            return float(fps)
    return None


# Blender's importer turns seconds into frames at the scene's rate: set it to the track's,
# so that frame k of the track is Blender's frame k.
fps = _track_fps(path)
if fps:
    scene.render.fps = max(1, round(fps))
    scene.render.fps_base = scene.render.fps / fps
bpy.ops.import_scene.gltf(filepath=path)
doc = {"file": path, "fps": scene.render.fps / scene.render.fps_base, "objects": [], "actions": []}
for ob in scene.objects:
    if ob.type != "MESH":
        continue
    me = ob.data
    entry = {"name": ob.name, "vertices": len(me.vertices), "shape_keys": []}
    keys = me.shape_keys
    if keys is not None:
        basis = np.array([v.co for v in keys.key_blocks[0].data])
        for kb in keys.key_blocks[1:]:
            co = np.array([v.co for v in kb.data])
            off = float(np.linalg.norm(co - basis, axis=1).max())
            entry["shape_keys"].append({"name": kb.name, "max_offset": off, "moves": off > 0})
        anim = keys.animation_data
        if anim is not None and anim.action is not None:
            act = anim.action
            start, end = (float(f) for f in act.frame_range)
            curves = []
            for fc in act.fcurves:
                frames = np.arange(int(np.floor(start)), int(np.ceil(end)) + 1)
                vals = [fc.evaluate(float(f)) for f in frames]
                curves.append(
                    {
                        "data_path": fc.data_path,
                        "keys": len(fc.keyframe_points),
                        "interpolation": fc.keyframe_points[0].interpolation
                        if len(fc.keyframe_points)
                        else None,
                        "min": float(min(vals)),
                        "max": float(max(vals)),
                    }
                )
            doc["actions"].append(
                {
                    "name": act.name,
                    "object": ob.name,
                    "frame_range": [start, end],
                    "fcurves": curves,
                }
            )
    doc["objects"].append(entry)
text = json.dumps(doc, indent=1)
print("BLENDER-CHECK " + json.dumps(doc))
if len(argv) > 1:
    with open(argv[1], "w") as f:
        f.write(text + "\n")
