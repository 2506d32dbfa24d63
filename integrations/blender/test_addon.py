"""The Blender add-on, headless with bpy from PyPI (`.ci/run` installs bpy 5.0.1, the last release
for CPython 3.11): a sphere under a sun, seen by a camera; the operator bakes, brings the UV map,
the image and the emission nodes; Cycles renders sparkles near the highlight, and none when the
map is zeroed. Run: SPARKLEBAKE=target/release/sparklebake python3 integrations/blender/test_addon.py
"""

import math
import os
import sys

import bpy
import numpy as np
from mathutils import Vector

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sparklebake_blender  # noqa: E402

SIZE = 128


def scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    # A 10 cm sphere seen from 60 cm: pixels of about 2 mm hold a few sparkles at most, as an
    # eye sees a paint at arm's length (a far, large sphere would average them into a sheen).
    bpy.ops.mesh.primitive_uv_sphere_add(segments=48, ring_count=24, radius=0.1)
    sphere = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    sun_data = bpy.data.lights.new("Sun", type="SUN")
    sun_data.energy = 3.0
    sun_data.angle = math.radians(0.534)
    sun = bpy.data.objects.new("Sun", sun_data)
    bpy.context.scene.collection.objects.link(sun)
    sun.rotation_euler = (math.radians(35), 0.0, math.radians(20))
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(cam)
    cam.location = (0.0, -0.6, 0.0)
    cam.rotation_euler = (math.radians(90), 0.0, 0.0)
    cam.data.lens = 70
    bpy.context.scene.camera = cam
    bpy.context.view_layer.objects.active = sphere
    sphere.select_set(True)
    return sphere, sun, cam


def render(path):
    s = bpy.context.scene
    s.render.engine = "CYCLES"
    s.cycles.device = "CPU"
    s.cycles.samples = 16
    s.cycles.seed = 1
    s.cycles.use_denoising = False
    s.render.resolution_x = s.render.resolution_y = SIZE
    s.render.image_settings.file_format = "OPEN_EXR"
    s.render.filepath = path
    s.world = bpy.data.worlds.new("black")
    s.world.color = (0.0, 0.0, 0.0)
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(path, check_existing=False)
    px = np.array(img.pixels[:], dtype=np.float32).reshape(SIZE, SIZE, 4)[:, :, :3]
    bpy.data.images.remove(img)
    return px.mean(axis=2)


def highlight_pixel(sphere, sun, cam):
    """Where the sun's mirror image sits on the sphere, in pixels (row from the bottom)."""
    to_light = (sun.matrix_world.to_3x3() @ Vector((0, 0, 1))).normalized()
    to_cam = (cam.location - sphere.location).normalized()
    n = (to_light + to_cam).normalized()
    from bpy_extras.object_utils import world_to_camera_view

    p = world_to_camera_view(bpy.context.scene, cam, sphere.location + n * sphere.dimensions.x / 2.0)
    return p.x * SIZE, p.y * SIZE


def main():
    sparklebake_blender.register()
    sphere, sun, cam = scene()
    result = bpy.ops.sparklebake.bake(resolution=1024, paint="coarse-silver", seed=3, uv="unwrap")
    assert result == {"FINISHED"}, result
    assert sparklebake_blender.UV_NAME in sphere.data.uv_layers, list(sphere.data.uv_layers)
    uvs = np.array([d.uv[:] for d in sphere.data.uv_layers[sparklebake_blender.UV_NAME].data])
    assert uvs.min() >= -1e-6 and uvs.max() <= 1 + 1e-6 and uvs.std() > 0.1, (uvs.min(), uvs.max())
    mat = sphere.data.materials[0]
    nodes = mat.node_tree.nodes
    tex = nodes["Sparkle map"]
    assert tex.image is not None and tex.image.colorspace_settings.name == "Non-Color"
    emit = nodes["Sparkle emission"]
    assert abs(emit.inputs["Strength"].default_value - sun.data.energy) < 1e-6
    assert emit.inputs["Color"].links[0].from_node == tex
    assert tex.inputs["Vector"].links[0].from_node.uv_map == sparklebake_blender.UV_NAME
    out = next(n for n in nodes if n.type == "OUTPUT_MATERIAL")
    assert out.inputs["Surface"].links[0].from_node.name == "Add sparkles", "the material was kept"

    work = os.environ.get("TMPDIR", "/tmp")
    figure = os.environ.get("SPARKLEBAKE_FIGURE")
    if figure:  # the README's picture: the same scene, larger, as a PNG
        s = bpy.context.scene
        s.render.engine, s.cycles.samples = "CYCLES", 32
        s.world = bpy.data.worlds.new("black")
        s.world.color = (0.0, 0.0, 0.0)
        s.render.resolution_x = s.render.resolution_y = 320
        s.render.image_settings.file_format = "PNG"
        s.render.filepath = figure
        bpy.ops.render.render(write_still=True)
    lit = render(os.path.join(work, "sparklebake-blender-lit.exr"))
    pixels = np.array(tex.image.pixels[:], dtype=np.float32)
    tex.image.pixels[:] = np.zeros_like(pixels).tolist()
    tex.image.update()
    dark = render(os.path.join(work, "sparklebake-blender-zeroed.exr"))

    # Sparkle pixels: brighter than the paint's own shading can make them (a grey diffuse and
    # specular surface under a sun of illuminance E reflects well under E).
    threshold = 1.5 * sun.data.energy
    print(f"rendered: brightest pixel {lit.max():.2f} with the map, {dark.max():.2f} without")
    ys, xs = np.nonzero(lit > threshold)
    assert len(xs) >= 5, f"only {len(xs)} sparkle pixels"
    assert (dark > threshold).sum() == 0, f"{(dark > threshold).sum()} sparkle pixels with the map zeroed"
    hx, hy = highlight_pixel(sphere, sun, cam)
    # Blender's pixel rows, like the camera view's y, start at the bottom.
    dist = np.hypot(xs - hx, ys - hy)
    near = (dist < 0.15 * SIZE).sum()
    assert 2 * near > len(xs), f"{near} of {len(xs)} sparkle pixels near the highlight at {hx:.0f}, {hy:.0f}"
    print(f"blender add-on: {len(xs)} sparkle pixels, {near} near the highlight, 0 with the map zeroed: ok")
    sparklebake_blender.unregister()


if __name__ == "__main__":
    main()
