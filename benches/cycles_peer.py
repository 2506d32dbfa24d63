"""Blender's Cycles baking a flake shader into an atlas of the mesh's own UVs, at one sample a
texel: the peer of a sparklebake bake that `cargo bench --bench bake -- cycles` times beside it,
in the same sitting. bpy from PyPI (5.0.1 is the last release for CPython 3.11).

The shader is the usual procedural metallic flake: a Voronoi cell per flake (cells of `FLAKE_M`
in object space), each cell tilting the normal by its own random vector, into a glossy BSDF, under
a sun of the real sun's angular size in sparklebake's default light direction. The bake is
COMBINED (what a look-development artist bakes), with the same gutter as sparklebake's default
(4 texels), on the CPU with THREADS threads. Only the bake call is timed: the import, the scene
and the image are made before, and the image is not saved (both favour Cycles).

Usage: python3 cycles_peer.py MESH.glb RESOLUTION THREADS
Prints: best-of-three seconds of the bake call, the texels baked, and Blender's version.
"""

import math
import sys
import time

import bpy
import numpy as np
from mathutils import Vector

# Flake size in object space, m: 50 um flakes on the bench's 1 m sphere.
FLAKE_M = 50e-6
# sparklebake's default light (`scene/options.rs`), towards the light, glTF's Y up.
TO_LIGHT_GLTF = (0.35, 0.45, 1.0)


def flake_material():
    m = bpy.data.materials.new("flakes")
    m.use_nodes = True
    nt = m.node_tree
    nt.nodes.clear()
    coords = nt.nodes.new("ShaderNodeTexCoord")
    voronoi = nt.nodes.new("ShaderNodeTexVoronoi")
    voronoi.inputs["Scale"].default_value = 1.0 / FLAKE_M
    # The cell's colour is a random vector per flake, in [0, 1]³: centred and scaled to tilt
    # the normal by up to about 15 degrees.
    centre = nt.nodes.new("ShaderNodeVectorMath")
    centre.operation = "MULTIPLY_ADD"
    centre.inputs[1].default_value = (0.5, 0.5, 0.5)
    centre.inputs[2].default_value = (-0.25, -0.25, -0.25)
    geometry = nt.nodes.new("ShaderNodeNewGeometry")
    tilt = nt.nodes.new("ShaderNodeVectorMath")
    tilt.operation = "ADD"
    normal = nt.nodes.new("ShaderNodeVectorMath")
    normal.operation = "NORMALIZE"
    glossy = nt.nodes.new("ShaderNodeBsdfGlossy")
    glossy.inputs["Roughness"].default_value = 0.02
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(coords.outputs["Object"], voronoi.inputs["Vector"])
    nt.links.new(voronoi.outputs["Color"], centre.inputs[0])
    nt.links.new(centre.outputs["Vector"], tilt.inputs[0])
    nt.links.new(geometry.outputs["Normal"], tilt.inputs[1])
    nt.links.new(tilt.outputs["Vector"], normal.inputs[0])
    nt.links.new(normal.outputs["Vector"], glossy.inputs["Normal"])
    nt.links.new(glossy.outputs["BSDF"], out.inputs["Surface"])
    return m


def scene(mesh, resolution, threads):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.import_scene.gltf(filepath=mesh) == {"FINISHED"}, mesh
    obj = next(o for o in bpy.data.objects if o.type == "MESH")
    assert len(obj.data.uv_layers) > 0, f"{mesh}: the bench needs a mesh with its own UVs"
    obj.data.materials.clear()
    material = flake_material()
    obj.data.materials.append(material)
    image = bpy.data.images.new("atlas", resolution, resolution, float_buffer=True)
    tex = material.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    material.node_tree.nodes.active = tex

    sun_data = bpy.data.lights.new("Sun", type="SUN")
    sun_data.energy = 3.0
    sun_data.angle = math.radians(0.534)
    sun = bpy.data.objects.new("Sun", sun_data)
    bpy.context.scene.collection.objects.link(sun)
    # glTF (x, y, z) is Blender (x, -z, y); a sun shines along its local -Z.
    x, y, z = TO_LIGHT_GLTF
    sun.rotation_euler = Vector((x, -z, y)).normalized().to_track_quat("Z", "Y").to_euler()

    s = bpy.context.scene
    s.world = bpy.data.worlds.new("black")
    s.world.color = (0.0, 0.0, 0.0)
    s.render.engine = "CYCLES"
    s.cycles.device = "CPU"
    s.cycles.samples = 1
    s.cycles.seed = 1
    # A denoiser is no part of a one-sample bake, and Blender's default one took 95 % of it.
    s.cycles.use_denoising = False
    s.render.threads_mode = "FIXED"
    s.render.threads = threads
    s.render.bake.margin = 4
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return image


def main():
    mesh, resolution, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    image = scene(mesh, resolution, threads)
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        assert bpy.ops.object.bake(type="COMBINED") == {"FINISHED"}
        best = min(best, time.perf_counter() - start)
    # A bake that lit nothing would be a cheap bake: the flakes' glints must be there.
    px = np.empty(resolution * resolution * 4, dtype=np.float32)
    image.pixels.foreach_get(px)
    rgb = px.reshape(-1, 4)[:, :3]
    assert np.isfinite(rgb).all() and rgb.max() > 0.0, "the Cycles bake came out black"
    print(f"{best:.6f} {resolution * resolution} {bpy.app.version_string}")


if __name__ == "__main__":
    main()
