"""sparklebake in Blender: bake a sparkle map onto the active mesh under the scene's sun, seen
from the active camera, and add it to the object's material as emission.

The operator exports the object (triangulated, in world space) to a temporary .glb, runs the
sparklebake binary on it, brings the atlas UVs back as a UV map named "Sparkle" (the object is
triangulated, since a chart may cut a quad in two; an object with modifiers keeps its faces
and gets the UVs by interpolation from the baked surface), loads the map
as non-colour data and adds `sun strength x map` as emission to the material (an existing
material is kept). The binary is the add-on preference, else $SPARKLEBAKE, else sparklebake on
the PATH. Errors from the binary appear in Blender's report as the one line it printed.
"""

import json
import math
import os
import shutil
import struct
import subprocess
import tempfile

import bmesh
import bpy
from mathutils import Vector, kdtree

bl_info = {
    "name": "sparklebake",
    "description": "Bake physically based sparkle maps of metallic paints onto the active mesh",
    "author": "sparklebake developers",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "Object > Bake Sparkle Map (F3: sparklebake)",
    "category": "Render",
}

UV_NAME = "Sparkle"


def to_gltf(v):
    """Blender is Z-up, glTF (and sparklebake) Y-up: (x, y, z) -> (x, z, -y)."""
    return (v[0], v[2], -v[1])


def from_gltf(v):
    return Vector((v[0], -v[2], v[1]))


def vec_arg(v):
    return ",".join(f"{c:.9g}" for c in v)


def find_binary(prefs_path):
    for candidate in (prefs_path, os.environ.get("SPARKLEBAKE"), shutil.which("sparklebake")):
        if candidate and os.path.isfile(candidate) and os.access(candidate, os.X_OK):
            return candidate
    return None


def read_glb(path):
    """Positions (glTF space), TEXCOORD_0 and triangle indices of the first primitive."""
    data = open(path, "rb").read()
    magic, _, _ = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF":
        raise ValueError(f"{path} is not a .glb")
    length, _ = struct.unpack_from("<II", data, 12)
    doc = json.loads(data[20 : 20 + length])
    bin_start = 20 + length + 8
    prim = doc["meshes"][0]["primitives"][0]

    def accessor(index, width, fmt):
        a = doc["accessors"][index]
        view = doc["bufferViews"][a["bufferView"]]
        start = bin_start + view.get("byteOffset", 0) + a.get("byteOffset", 0)
        size = struct.calcsize("<" + fmt)
        stride = view.get("byteStride", size * width)
        return [struct.unpack_from("<" + fmt * width, data, start + k * stride) for k in range(a["count"])]

    positions = accessor(prim["attributes"]["POSITION"], 3, "f")
    uvs = accessor(prim["attributes"]["TEXCOORD_0"], 2, "f")
    kind = {5121: "B", 5123: "H", 5125: "I"}[doc["accessors"][prim["indices"]]["componentType"]]
    indices = [i[0] for i in accessor(prim["indices"], 1, kind)]
    return positions, uvs, indices


def scene_sun(scene):
    for obj in scene.objects:
        if obj.type == "LIGHT" and obj.data.type == "SUN":
            return obj
    return None


def triangulated_copy(obj, context):
    """A temporary object: the evaluated mesh of `obj`, triangulated, in world space."""
    depsgraph = context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = bpy.data.meshes.new_from_object(evaluated)
    mesh.transform(obj.matrix_world)
    bm = bmesh.new()
    bm.from_mesh(mesh)
    bmesh.ops.triangulate(bm, faces=bm.faces[:])
    bm.to_mesh(mesh)
    bm.free()
    temp = bpy.data.objects.new(obj.name + ".sparkle", mesh)
    context.scene.collection.objects.link(temp)
    return temp


def set_sparkle_uvs(obj, glb):
    """Fills the object's Sparkle UV map from the baked mesh, triangle by triangle: each baked
    triangle (world space) is matched to the nearest triangle of the object, and each corner to
    its nearest corner. Exact when the object's faces are the baked triangles."""
    positions, uvs, indices = read_glb(glb)
    mesh = obj.data
    layer = mesh.uv_layers.get(UV_NAME) or mesh.uv_layers.new(name=UV_NAME)
    world = obj.matrix_world
    co = [world @ v.co for v in mesh.vertices]
    tree = kdtree.KDTree(len(mesh.polygons))
    for p in mesh.polygons:
        tree.insert(sum((co[i] for i in p.vertices), Vector()) / len(p.vertices), p.index)
    tree.balance()
    for t in range(len(indices) // 3):
        corners = [from_gltf(positions[indices[3 * t + k]]) for k in range(3)]
        _, face, _ = tree.find(sum(corners, Vector()) / 3.0)
        poly = mesh.polygons[face]
        for k, c in enumerate(corners):
            loop = min(poly.loop_indices, key=lambda li: (co[mesh.loops[li].vertex_index] - c).length)
            u, v = uvs[indices[3 * t + k]]
            layer.data[loop].uv = (u, 1.0 - v)  # glTF's v runs down the image, Blender's up


def triangulate(obj):
    """Splits the object's faces into triangles: the atlas's charts may cut a quad in two, and a
    face corner holds one UV."""
    bm = bmesh.new()
    bm.from_mesh(obj.data)
    bmesh.ops.triangulate(bm, faces=bm.faces[:])
    bm.to_mesh(obj.data)
    bm.free()
    obj.data.update()


def transfer_uvs(source, target, context):
    if UV_NAME not in target.data.uv_layers:
        target.data.uv_layers.new(name=UV_NAME)
    mod = target.modifiers.new("SparkleUV", "DATA_TRANSFER")
    mod.object = source
    mod.use_loop_data = True
    mod.data_types_loops = {"UV"}
    mod.loop_mapping = "POLYINTERP_NEAREST"
    mod.layers_uv_select_src = UV_NAME
    mod.layers_uv_select_dst = UV_NAME
    with context.temp_override(object=target, active_object=target, selected_objects=[target]):
        bpy.ops.object.modifier_apply(modifier=mod.name)


def add_emission(obj, image, strength):
    """`strength x map` as emission, added to the object's material (made if it has none)."""
    if not obj.data.materials:
        mat = bpy.data.materials.new(obj.name + " paint")
        mat.use_nodes = True
        obj.data.materials.append(mat)
    mat = obj.data.materials[0]
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    out = next((n for n in nodes if n.type == "OUTPUT_MATERIAL"), None) or nodes.new("ShaderNodeOutputMaterial")
    previous = out.inputs["Surface"].links[0].from_socket if out.inputs["Surface"].links else None
    uv = nodes.new("ShaderNodeUVMap")
    uv.uv_map = UV_NAME
    tex = nodes.new("ShaderNodeTexImage")
    tex.name = tex.label = "Sparkle map"
    tex.image = image
    tex.interpolation = "Closest"
    links.new(uv.outputs["UV"], tex.inputs["Vector"])
    emit = nodes.new("ShaderNodeEmission")
    emit.name = emit.label = "Sparkle emission"
    emit.inputs["Strength"].default_value = strength
    links.new(tex.outputs["Color"], emit.inputs["Color"])
    if previous is None:
        links.new(emit.outputs["Emission"], out.inputs["Surface"])
    else:
        add = nodes.new("ShaderNodeAddShader")
        add.name = add.label = "Add sparkles"
        links.new(previous, add.inputs[0])
        links.new(emit.outputs["Emission"], add.inputs[1])
        links.new(add.outputs["Shader"], out.inputs["Surface"])


class SPARKLEBAKE_OT_bake(bpy.types.Operator):
    """Bake a sparkle map onto the active mesh under the scene's sun, seen from the active camera"""

    bl_idname = "sparklebake.bake"
    bl_label = "Bake Sparkle Map"
    bl_options = {"REGISTER", "UNDO"}

    resolution: bpy.props.IntProperty(name="Resolution", default=1024, min=16, max=16384)
    paint: bpy.props.StringProperty(name="Paint", default="silver", description="A preset or a paint TOML file")
    seed: bpy.props.IntProperty(name="Seed", default=1, min=0)
    uv: bpy.props.EnumProperty(
        name="UVs",
        items=[
            ("auto", "Auto", "The mesh's own UVs when usable, else unwrap"),
            ("unwrap", "Unwrap", "sparklebake's own unwrap"),
            ("existing", "Existing", "The mesh's own UVs, or an error"),
        ],
        default="auto",
    )

    @classmethod
    def poll(cls, context):
        return context.active_object is not None and context.active_object.type == "MESH"

    def execute(self, context):
        obj = context.active_object
        sun, camera = scene_sun(context.scene), context.scene.camera
        if sun is None or camera is None:
            self.report({"ERROR"}, "sparklebake needs a sun lamp and an active camera in the scene")
            return {"CANCELLED"}
        prefs = context.preferences.addons.get(__package__)
        binary = find_binary(prefs.preferences.binary if prefs else "")
        if binary is None:
            self.report({"ERROR"}, "no sparklebake binary: set it in the add-on's preferences, $SPARKLEBAKE or PATH")
            return {"CANCELLED"}
        work = tempfile.mkdtemp(prefix="sparklebake-")
        temp = triangulated_copy(obj, context)
        try:
            glb = os.path.join(work, "mesh.glb")
            for o in context.selected_objects:
                o.select_set(False)
            temp.select_set(True)
            with context.temp_override(active_object=temp, selected_objects=[temp]):
                bpy.ops.export_scene.gltf(
                    filepath=glb, export_format="GLB", use_selection=True, export_materials="NONE", export_yup=True
                )
            to_light = sun.matrix_world.to_3x3() @ Vector((0.0, 0.0, 1.0))  # a sun shines along its -Z
            out = os.path.join(work, "sparkle.exr")
            args = [
                binary, "bake", "--quiet", "--mesh", glb, "--resolution", str(self.resolution),
                "--paint", bpy.path.abspath(self.paint) if self.paint.endswith(".toml") else self.paint,
                "--seed", str(self.seed), "--uv", self.uv, "--channels", "rgb,A",
                f"--light-dir={vec_arg(to_gltf(to_light))}",
                f"--light-radius-deg={max(math.degrees(sun.data.angle) / 2.0, 1e-4):.9g}",
                f"--camera={vec_arg(to_gltf(camera.matrix_world.translation))}",
                "--out", out,
            ]
            run = subprocess.run(args, capture_output=True, text=True)
            if run.returncode != 0:
                lines = [l for l in run.stderr.strip().splitlines() if l.strip()]
                self.report({"ERROR"}, lines[-1] if lines else f"sparklebake exited with {run.returncode}")
                return {"CANCELLED"}
            baked = os.path.join(work, "sparkle.glb")
            if obj.modifiers:
                # The baked surface is the evaluated one: its UVs reach the object's own faces
                # by interpolation, close to exact for modifiers that keep the shape.
                set_sparkle_uvs(temp, baked)
                transfer_uvs(temp, obj, context)
            else:
                triangulate(obj)
                set_sparkle_uvs(obj, baked)
            image = bpy.data.images.load(out, check_existing=False)
            image.name = obj.name + " sparkle"
            image.colorspace_settings.name = "Non-Color"
            image.pack()
            add_emission(obj, image, sun.data.energy)
        finally:
            mesh = temp.data
            bpy.data.objects.remove(temp)
            bpy.data.meshes.remove(mesh)
            shutil.rmtree(work, ignore_errors=True)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        self.report({"INFO"}, run.stdout.strip().splitlines()[-1] if run.stdout.strip() else "baked")
        return {"FINISHED"}


class SparklebakePreferences(bpy.types.AddonPreferences):
    bl_idname = __package__

    binary: bpy.props.StringProperty(name="sparklebake binary", subtype="FILE_PATH", default="")

    def draw(self, context):
        self.layout.prop(self, "binary")


def menu(self, context):
    self.layout.operator(SPARKLEBAKE_OT_bake.bl_idname)


CLASSES = (SPARKLEBAKE_OT_bake, SparklebakePreferences)


def register():
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.VIEW3D_MT_object.append(menu)


def unregister():
    bpy.types.VIEW3D_MT_object.remove(menu)
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)
