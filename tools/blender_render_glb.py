"""Render a GLB in Blender (workbench, texture colours) with one shape key at 1: a look at
the UVs, the texture and a morph target as Blender shows them.

    blender -b --factory-startup --python tools/blender_render_glb.py -- IN.glb OUT.png KEY
"""

import sys

import numpy as np

if not hasattr(np, "bool"):
    np.bool = bool
import bpy
import mathutils

path = sys.argv[sys.argv.index("--") + 1]
out = sys.argv[sys.argv.index("--") + 2]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)
ob = [o for o in bpy.context.scene.objects if o.type == "MESH"][0]
kb = ob.data.shape_keys.key_blocks
kb[sys.argv[sys.argv.index("--") + 3]].value = 1.0
sc = bpy.context.scene
sc.render.engine = "BLENDER_WORKBENCH"
sc.display.shading.color_type = "TEXTURE"
sc.render.resolution_x = sc.render.resolution_y = 500
cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
sc.collection.objects.link(cam)
sc.camera = cam
bb = [ob.matrix_world @ mathutils.Vector(c) for c in ob.bound_box]
ctr = sum(bb, mathutils.Vector()) / 8
size = max((b - ctr).length for b in bb)
cam.location = ctr + mathutils.Vector((0, -2.2 * size, 0.2 * size))
cam.rotation_euler = (
    (mathutils.Vector((0, 0, 0)) - mathutils.Vector((0, -1, 0.1)))
    .to_track_quat("-Z", "Y")
    .to_euler()
)
sc.render.filepath = out
bpy.ops.render.render(write_still=True)
