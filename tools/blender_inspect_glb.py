"""Run inside Blender (``blender -b --factory-startup --python tools/blender_inspect_glb.py --
FILE.glb``): import a GLB and print, as one JSON line, what a user would check: vertex count,
UV layers, materials with their base-colour images, and each shape key's name and largest
displacement. Used by ``tools/check_exports.py``."""

import json
import sys

import numpy as np

if not hasattr(np, "bool"):
    np.bool = bool  # Blender 3.4's glTF importer still uses np.bool

import bpy  # noqa: E402


def _feeds_base_color(node, depth=0):
    """Whether the node's output reaches a Principled BSDF's Base Color (through mix nodes)."""
    for output in node.outputs:
        for link in output.links:
            to = link.to_node
            if to.type == "BSDF_PRINCIPLED" and link.to_socket.name == "Base Color":
                return True
            if depth < 4 and _feeds_base_color(to, depth + 1):
                return True
    return False


path = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)
meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
out = {"file": path, "objects": []}
for ob in meshes:
    me = ob.data
    materials = []
    for mat in me.materials:
        images = []
        if mat and mat.use_nodes:
            for node in mat.node_tree.nodes:
                if node.type == "TEX_IMAGE" and node.image is not None:
                    linked = _feeds_base_color(node)
                    images.append(
                        {
                            "name": node.image.name,
                            "size": list(node.image.size),
                            "base_color": linked,
                        }
                    )
        materials.append({"name": mat.name if mat else None, "images": images})
    keys = []
    if me.shape_keys:
        blocks = me.shape_keys.key_blocks
        basis = np.array([v.co[:] for v in blocks[0].data])
        for kb in blocks[1:]:
            co = np.array([v.co[:] for v in kb.data])
            keys.append({"name": kb.name, "max_move": float(np.abs(co - basis).max())})
    out["objects"].append(
        {
            "name": ob.name,
            "vertices": len(me.vertices),
            "polygons": len(me.polygons),
            "uv_layers": [uv.name for uv in me.uv_layers],
            "materials": materials,
            "shape_keys": keys,
        }
    )
print("INSPECT " + json.dumps(out))
