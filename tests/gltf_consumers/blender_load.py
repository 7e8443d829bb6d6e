"""Imports a glTF file with Blender's own glTF importer (Blender as the `bpy`
module), reports the Principled BSDF it built, and renders the sample with
Cycles on the CPU: a 128 × 128 view along the quad's normal, lit by a sun
from 30° off it. Prints one JSON line; exits 1 unless the base colour,
normal map, roughness and anisotropy inputs are fed by the bundle's
textures and the render shows the sample (mean brightness above black).

    python blender_load.py BUNDLE/material.gltf OUT.png
"""
import json
import math
import sys

import bpy
import mathutils
import numpy as np

path, png = sys.argv[-2], sys.argv[-1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)
obj = next(o for o in bpy.data.objects if o.type == "MESH")
mat = obj.active_material
bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")


def sources(socket):
    """The node types (and image names) feeding an input, following links upstream."""
    seen, todo = [], [l.from_node for l in socket.links]
    while todo:
        n = todo.pop()
        seen.append(n.type + (":" + n.image.name if getattr(n, "image", None) else ""))
        todo.extend(l.from_node for i in n.inputs for l in i.links)
    return sorted(set(seen))


linked = {i.name: sources(i) for i in bsdf.inputs if i.is_linked}
images = sorted((n.image.name, tuple(n.image.size)) for n in mat.node_tree.nodes if n.type == "TEX_IMAGE" and n.image)

scene = bpy.context.scene
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = 16
scene.render.resolution_x = scene.render.resolution_y = 128
scene.render.filepath = png
centre = sum((obj.matrix_world @ mathutils.Vector(c) for c in obj.bound_box), mathutils.Vector()) / 8
normal = (obj.matrix_world.to_3x3() @ obj.data.polygons[0].normal).normalized()
cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
scene.collection.objects.link(cam)
cam.location = centre + 1.8 * normal
cam.rotation_euler = (centre - cam.location).to_track_quat("-Z", "Y").to_euler()
scene.camera = cam
sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
sun.data.energy = 3.0
# A sun shines along its local −Z: point +Z 30° off the normal.
tilt = mathutils.Matrix.Rotation(math.radians(30), 3, cam.matrix_world.to_3x3().col[0])
sun.rotation_euler = (tilt @ normal).to_track_quat("Z", "Y").to_euler()
scene.collection.objects.link(sun)
bpy.ops.render.render(write_still=True)
shot = bpy.data.images.load(png)
pixels = np.array(shot.pixels[:]).reshape(-1, shot.channels)[:, :3]
out = {
    "object": obj.name, "faces": len(obj.data.polygons), "material": mat.name,
    "linked": linked, "images": images, "render": png, "render_mean": float(pixels.mean()),
}
print("BLENDER " + json.dumps(out))
want = {"Base Color": "diffuse_fresnel", "Normal": "gltf_normal", "Roughness": "gltf_orm", "Anisotropic": "gltf_anisotropy"}
ok = all(any(img in s for s in linked.get(k, [])) for k, img in want.items()) and out["render_mean"] > 0.02
sys.exit(0 if ok else 1)
