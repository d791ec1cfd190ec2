"""Apply a SceneSpec to Blender: template, world light, lights, camera, objects, materials.

The only place (with synth/blender/passes.py) that touches bpy. Blender state is global, so
every scene starts by loading its template file afresh and orphans are purged after it.
"""

from __future__ import annotations

import bpy
import numpy as np

from posecore.conventions import blender_cam_from_opencv_cam
from synth.materials import backdrop_uv, object_materials
from synth.pool import build_mesh
from synth.spec import MaterialSpec, ObjectSpec, SceneSpec

#: Sensor width used for every camera (mm); only the ratio lens / sensor matters.
SENSOR_WIDTH_MM = 36.0


def load_template(path: str) -> None:
    """Replace Blender's whole state by the template file."""
    bpy.ops.wm.open_mainfile(filepath=path, load_ui=False)


def purge_orphans() -> None:
    """Free meshes, materials and images no object uses (keeps memory flat over many scenes)."""
    bpy.data.orphans_purge(do_local_ids=True, do_linked_ids=True, do_recursive=True)


def set_camera(K: np.ndarray, width: int, height: int, world_from_cam: np.ndarray):
    """Create (or update) the scene camera so that it renders exactly the OpenCV camera K
    (pixel-centre convention; docs/blender.md) at world_from_cam (OpenCV axes)."""
    scene = bpy.context.scene
    cam = scene.camera
    if cam is None:
        data = bpy.data.cameras.new("c2f_camera")
        cam = bpy.data.objects.new("c2f_camera", data)
        scene.collection.objects.link(cam)
        scene.camera = cam
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    data = cam.data
    data.type = "PERSP"
    data.sensor_fit = "HORIZONTAL"
    data.sensor_width = SENSOR_WIDTH_MM
    data.lens = fx * SENSOR_WIDTH_MM / width
    scene.render.resolution_x = int(width)
    scene.render.resolution_y = int(height)
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = 1.0
    scene.render.pixel_aspect_y = fx / fy
    data.shift_x = -(cx - (width - 1) / 2) / width
    data.shift_y = (cy - (height - 1) / 2) / width * (scene.render.pixel_aspect_y / 1.0)
    data.clip_start = 0.01
    data.clip_end = 1e4
    M = np.asarray(world_from_cam) @ blender_cam_from_opencv_cam()
    cam.matrix_world = _matrix(M)
    return cam


def _matrix(M: np.ndarray):
    import mathutils

    return mathutils.Matrix([list(map(float, row)) for row in M])


def set_world(hdri: str, strength: float, rotation: float) -> None:
    """Environment light and background from an HDRI (rotated about z)."""
    scene = bpy.context.scene
    world = bpy.data.worlds.new("c2f_world")
    scene.world = world
    world.use_nodes = True
    # Automatic resolution builds a large importance map per render (about 1 s on 2 cores,
    # measured); 256 keeps importance sampling of the HDRI at a fraction of the cost.
    world.cycles.sampling_method = "MANUAL"
    world.cycles.sample_map_resolution = 256
    nt = world.node_tree
    nt.nodes.clear()
    coord = nt.nodes.new("ShaderNodeTexCoord")
    mapping = nt.nodes.new("ShaderNodeMapping")
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, rotation)
    env = nt.nodes.new("ShaderNodeTexEnvironment")
    env.image = bpy.data.images.load(hdri, check_existing=True)
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = strength
    out = nt.nodes.new("ShaderNodeOutputWorld")
    nt.links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
    nt.links.new(mapping.outputs["Vector"], env.inputs["Vector"])
    nt.links.new(env.outputs["Color"], bg.inputs["Color"])
    nt.links.new(bg.outputs["Background"], out.inputs["Surface"])


def add_lights(spec: SceneSpec) -> None:
    for i, light in enumerate(spec.lights):
        data = bpy.data.lights.new(f"c2f_light_{i}", type=light.kind)
        data.energy = light.power_w
        data.color = light.color
        if light.kind == "AREA":
            data.size = light.size
        else:
            data.shadow_soft_size = light.size
        obj = bpy.data.objects.new(f"c2f_light_{i}", data)
        obj.location = light.location
        bpy.context.scene.collection.objects.link(obj)
        # Area lights face -z: turn them toward the scene origin.
        direction = -np.asarray(light.location, float)
        obj.rotation_euler = _look_rotation(direction)


def _look_rotation(direction: np.ndarray):
    import mathutils

    return mathutils.Vector(direction.tolist()).to_track_quat("-Z", "Y").to_euler()


def make_material(name: str, spec: MaterialSpec, texture_image=None):
    """A Principled BSDF material; textures are box-mapped in object coordinates."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    bsdf = nt.nodes.get("Principled BSDF")
    bsdf.inputs["Roughness"].default_value = spec.roughness
    bsdf.inputs["Metallic"].default_value = spec.metallic
    bsdf.inputs["Base Color"].default_value = (*spec.color, 1.0)
    if spec.kind in ("texture", "noise"):
        coord = nt.nodes.new("ShaderNodeTexCoord")
        mapping = nt.nodes.new("ShaderNodeMapping")
        mapping.inputs["Scale"].default_value = (spec.scale,) * 3
        nt.links.new(coord.outputs["Object"], mapping.inputs["Vector"])
        if spec.kind == "texture" and texture_image is not None:
            tex = nt.nodes.new("ShaderNodeTexImage")
            tex.image = texture_image
            tex.projection = "BOX"
            tex.projection_blend = 0.2
            nt.links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
            nt.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
        else:
            noise = nt.nodes.new("ShaderNodeTexNoise")
            noise.inputs["Scale"].default_value = 3.0
            noise.inputs["Detail"].default_value = 6.0
            ramp = nt.nodes.new("ShaderNodeValToRGB")
            ramp.color_ramp.elements[0].color = (*spec.color, 1.0)
            ramp.color_ramp.elements[1].color = (*spec.color2, 1.0)
            nt.links.new(mapping.outputs["Vector"], noise.inputs["Vector"])
            nt.links.new(noise.outputs["Fac"], ramp.inputs["Fac"])
            nt.links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def texture_image(textures, seed: int, size: int = 256):
    """A bpy image filled with a texture sample (H, W, 3 uint8) from the texture source."""
    rgb = textures.sample(np.random.default_rng(seed), size, size)
    img = bpy.data.images.new(f"c2f_tex_{seed}", width=size, height=size, alpha=False)
    rgba = np.ones((size, size, 4), np.float32)
    # Blender images are bottom-up and linear; the texture is sRGB: convert.
    srgb = rgb[::-1].astype(np.float32) / 255.0
    rgba[..., :3] = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    img.pixels.foreach_set(rgba.ravel())
    img.pack()
    return img


def _material_for(name: str, spec: MaterialSpec, textures):
    image = texture_image(textures, spec.texture_seed) if spec.kind == "texture" else None
    return make_material(name, spec, image)


def add_object(obj_spec: ObjectSpec, textures):
    """Create the mesh object of a spec; pass_index = gt_id + 1 (0 is background)."""
    built = build_mesh(obj_spec.source)
    mesh = bpy.data.meshes.new(f"c2f_mesh_{obj_spec.gt_id}")
    mesh.from_pydata(built.vertices.tolist(), [], built.faces.tolist())
    mesh.update()
    inst = built.instance
    n_parts = max(1, built.n_parts)
    specs = object_materials(
        obj_spec.materials, obj_spec.body, inst.part_materials, inst.part_colors
    )
    shared: dict[int, object] = {}  # parts painted with one body material share it
    for p in range(n_parts):
        spec = specs[p]
        if obj_spec.body is None or id(spec) not in shared:
            mat = _material_for(f"c2f_mat_{obj_spec.gt_id}_{p}", spec, textures)
            shared[id(spec)] = mat
        mesh.materials.append(shared[id(spec)])
    if n_parts > 1:
        mesh.polygons.foreach_set("material_index", built.part_ids.astype(np.int32))
    obj = bpy.data.objects.new(f"c2f_obj_{obj_spec.gt_id}", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.pass_index = obj_spec.gt_id + 1
    set_object_pose(obj, np.asarray(obj_spec.world_from_obj), obj_spec.scale)
    return obj


def set_object_pose(obj, world_from_obj: np.ndarray, scale: float) -> None:
    """Place an object: world_from_obj (4, 4) metres, then a uniform mesh scale."""
    M = np.asarray(world_from_obj, float).copy()
    M[:3, :3] = M[:3, :3] * scale
    obj.matrix_world = _matrix(M)


def apply_surfaces(spec: SceneSpec, textures) -> None:
    """Random materials on the template's named surfaces (ground, walls)."""
    for name, mat_spec in spec.surfaces.items():
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != "MESH":
            continue
        obj.data.materials.clear()
        obj.data.materials.append(_material_for(f"c2f_surface_{name}", mat_spec, textures))
        obj.pass_index = 0


def _photo_image(name: str):
    """A bpy image of a backdrop photo: "skimage:NAME" (scikit-image's bundled data, stored
    as sRGB bytes) or an image file Blender reads."""
    if not name.startswith("skimage:"):
        img = bpy.data.images.load(name, check_existing=True)
        img.colorspace_settings.name = "sRGB"
        return img
    import skimage.data

    rgb = getattr(skimage.data, name.split(":", 1)[1])()
    if isinstance(rgb, tuple):  # stereo pairs: the left view
        rgb = rgb[0]
    rgb = np.asarray(rgb)
    if rgb.dtype == np.bool_:
        rgb = rgb.astype(np.uint8) * 255
    if rgb.ndim == 2:
        rgb = np.repeat(rgb[:, :, None], 3, axis=2)
    h, w = rgb.shape[:2]
    img = bpy.data.images.new(f"c2f_backdrop_{name}", width=w, height=h, alpha=False)
    img.colorspace_settings.name = "sRGB"
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = rgb[::-1, :, :3].astype(np.float32) / 255.0  # bottom-up, sRGB bytes
    img.pixels.foreach_set(rgba.ravel())
    img.pack()
    return img


def add_backdrop(spec: SceneSpec):
    """The backdrop photo on a camera-facing plane `distance` along the optical axis, filling
    the frame (5% past each border); camera rays only, pass index 0 (background)."""
    bd = spec.backdrop
    K = np.asarray(spec.K, float)
    z = float(bd.distance)
    mx, my = 0.05 * spec.width, 0.05 * spec.height
    u = np.array([-0.5 - mx, spec.width - 0.5 + mx])
    v = np.array([-0.5 - my, spec.height - 0.5 + my])
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    # corners in camera (OpenCV) coordinates: top-left, top-right, bottom-right, bottom-left
    cam = np.array([[x[0], y[0], z], [x[1], y[0], z], [x[1], y[1], z], [x[0], y[1], z]])
    M = np.asarray(spec.world_from_cam, float)
    world = cam @ M[:3, :3].T + M[:3, 3]
    mesh = bpy.data.meshes.new("c2f_backdrop")
    mesh.from_pydata(world.tolist(), [], [[0, 3, 2, 1]])  # facing the camera
    mesh.update()
    image = _photo_image(bd.image)
    u0, v0, u1, v1 = backdrop_uv(tuple(image.size), (x[1] - x[0]) / (y[1] - y[0]), bd)
    if bd.flip:
        u0, u1 = u1, u0
    uv = mesh.uv_layers.new(name="UVMap")
    corner_uv = {0: (u0, v1), 1: (u1, v1), 2: (u1, v0), 3: (u0, v0)}
    for loop in mesh.loops:
        uv.data[loop.index].uv = corner_uv[loop.vertex_index]
    mat = bpy.data.materials.new("c2f_backdrop")
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.extension = "EXTEND"
    em = nt.nodes.new("ShaderNodeEmission")
    em.inputs["Strength"].default_value = float(bd.strength)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(tex.outputs["Color"], em.inputs["Color"])
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    mesh.materials.append(mat)
    obj = bpy.data.objects.new("c2f_backdrop", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.pass_index = 0
    obj.visible_diffuse = obj.visible_glossy = obj.visible_transmission = False
    obj.visible_volume_scatter = obj.visible_shadow = False
    obj["c2f_backdrop"] = True
    return obj


def move_backdrop(spec: SceneSpec, world_from_cam: np.ndarray, distance: float) -> None:
    """Put the backdrop plane (add_backdrop, made for spec.world_from_cam at
    spec.backdrop.distance) in front of another camera `world_from_cam` (4, 4), `distance`
    metres along its optical axis, filling its frame the same way (the scene's K): the
    plane's camera-frame corners scale with the distance, so the move is world_from_cam @
    (distance / spec distance) @ cam_from_world of the spec's camera. The spec's own camera
    restores the plane exactly (identity). No backdrop: nothing."""
    obj = next((o for o in bpy.context.scene.objects if o.get("c2f_backdrop")), None)
    if obj is None or spec.backdrop is None:
        return
    M0 = np.asarray(spec.world_from_cam, float)
    M = np.asarray(world_from_cam, float)
    if np.array_equal(M, M0) and distance == spec.backdrop.distance:
        obj.matrix_world = _matrix(np.eye(4))
        return
    S = np.diag([distance / spec.backdrop.distance] * 3 + [1.0])
    obj.matrix_world = _matrix(M @ S @ np.linalg.inv(M0))


def build_scene(spec: SceneSpec, textures) -> dict[int, object]:
    """Load the template and add world, lights, camera, the backdrop and the objects;
    gt_id -> bpy object."""
    load_template(spec.template)
    set_world(spec.hdri, spec.hdri_strength, spec.hdri_rotation)
    add_lights(spec)
    set_camera(np.asarray(spec.K), spec.width, spec.height, np.asarray(spec.world_from_cam))
    apply_surfaces(spec, textures)
    if spec.backdrop is not None:
        add_backdrop(spec)
    return {o.gt_id: add_object(o, textures) for o in spec.objects}


__all__ = ["add_backdrop", "build_scene", "move_backdrop", "purge_orphans", "set_camera",
           "set_object_pose"]  # fmt: skip
