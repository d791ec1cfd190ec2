"""Render passes: the exact label pass (object index + planar depth), optionally with the
label maps' passes (object coordinates for NOCS, normals), and the RGB pass.

Label pass (docs/blender.md "Exact labels"): 1 sample per pixel, pixel filter 0.01 px,
an emission material override and no bounces, passes Z and Object Index, written to a
multi-layer EXR and read back with OpenEXR. Bit-exact against pixel-centre ray casting, with
rolled cameras and off-centre principal points too (the camera comes from K and
world_from_cam alone). A backdrop photo plane (synth.blender.scene.add_backdrop) stands
behind every object: background here (pass index 0), its depth recorded like the template's
surfaces, and hidden with every other mesh in a full-silhouette (`only`) pass.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import bpy
import numpy as np

from synth.blender.scene import set_camera

_OVERRIDE_NAME = "c2f_label_emission"
_PLAIN_WORLD = "c2f_label_world"


#: the view layer AOV that carries each hit's object coordinates in a label-maps pass
_OBJECT_AOV = "c2f_object"
_MAPS_OVERRIDE_NAME = "c2f_label_maps"


@dataclass
class LabelPass:
    """id_map (H, W) int32: pass_index of the front object (0 = background); depth (H, W)
    float32 planar camera z in metres (0 = no surface). A label-maps pass (render_labels
    with `maps`) adds, at the same rays: object_coords (H, W, 3) float32, the hit point in
    its object's own mesh frame (Blender's object texture coordinates: before the object's
    world matrix and scale), and normals_world (H, W, 3) float32, the unit shading normal in
    world axes, turned towards the camera by Cycles; both 0 where there is no surface."""

    id_map: np.ndarray
    depth: np.ndarray
    object_coords: np.ndarray | None = None
    normals_world: np.ndarray | None = None


#: GPU backends of Cycles in order of preference (OptiX: NVIDIA RTX cores; CUDA: any NVIDIA)
GPU_BACKENDS = ("OPTIX", "CUDA")


def gpu_backend() -> tuple[str, list[str]] | None:
    """Enable the first Cycles GPU backend that sees a device: (backend, device names), or
    None when Cycles sees no OptiX or CUDA device (the CPU is then the only choice)."""
    prefs = bpy.context.preferences.addons["cycles"].preferences
    for kind in GPU_BACKENDS:
        try:
            prefs.compute_device_type = kind
        except TypeError:  # a backend this build of Cycles does not have
            continue
        prefs.get_devices()
        found = [d for d in prefs.devices if d.type == kind]
        if found:
            for d in prefs.devices:
                d.use = d.type == kind
            return kind, [d.name for d in found]
    return None


def resolve_device(preference: str) -> str:
    """ "CPU" or "GPU" for `c2f synth --device auto|cpu|gpu` (ValueError for gpu without one)."""
    if preference == "cpu":
        return "CPU"
    found = gpu_backend()
    if found is None and preference == "gpu":
        raise ValueError("--device gpu: Cycles sees no OptiX or CUDA device; use cpu or auto")
    return "CPU" if found is None else "GPU"


def configure_engine(threads: int, device: str = "CPU") -> None:
    """Cycles on `device` ("CPU", or "GPU" after resolve_device enabled a backend) with
    reduced bounces and the Standard view transform. The label passes are the same rays on
    either device (1 sample, 0.01 px filter): their ids and depths do not depend on it."""
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = device
    scene.render.threads_mode = "FIXED"
    scene.render.threads = max(1, int(threads))
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.cycles.use_light_tree = False
    scene.render.use_persistent_data = False
    vl = scene.view_layers[0]
    vl.use_pass_z = True
    vl.use_pass_object_index = True


def _plain_world():
    """A node-less black world: the label pass must not build the HDRI's importance map
    (about 0.8 s per render at any resolution)."""
    world = bpy.data.worlds.get(_PLAIN_WORLD)
    if world is None:
        world = bpy.data.worlds.new(_PLAIN_WORLD)
        world.use_nodes = False
        world.color = (0.0, 0.0, 0.0)
    return world


def _new_emission_material(name: str):
    """A new material `name` whose surface is one Emission node (its colour set per object by
    the pass that uses it)."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    em = nt.nodes.new("ShaderNodeEmission")
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(em.outputs["Emission"], out.inputs["Surface"])
    return mat


def _emission_override():
    mat = bpy.data.materials.get(_OVERRIDE_NAME)
    return mat if mat is not None else _new_emission_material(_OVERRIDE_NAME)


def _maps_override():
    """The emission override of a label-maps pass plus an AOV output of the object texture
    coordinates (each hit point in its object's mesh frame, exact: no interpolation)."""
    mat = bpy.data.materials.get(_MAPS_OVERRIDE_NAME)
    if mat is None:
        mat = _new_emission_material(_MAPS_OVERRIDE_NAME)
        nt = mat.node_tree
        coord = nt.nodes.new("ShaderNodeTexCoord")
        aov = nt.nodes.new("ShaderNodeOutputAOV")
        aov.aov_name = _OBJECT_AOV
        nt.links.new(coord.outputs["Object"], aov.inputs["Color"])
    return mat


def _set_bounces(diffuse: int, glossy: int, transmission: int, transparent: int, total: int):
    c = bpy.context.scene.cycles
    c.diffuse_bounces, c.glossy_bounces = diffuse, glossy
    c.transmission_bounces, c.transparent_max_bounces = transmission, transparent
    c.volume_bounces = 0
    c.max_bounces = total


def render_labels(
    exr_path: str,
    K: np.ndarray,
    width: int,
    height: int,
    world_from_cam: np.ndarray,
    only: list | None = None,
    maps: tuple[str, ...] = (),
) -> LabelPass:
    """Render the label pass with the camera K at (width, height).

    Args:
        only: when given, the objects (bpy) that stay visible; every other mesh object is
            hidden for this pass (a full-silhouette pass of one object).
        maps: label maps to add to this pass ("nocs": object coordinates through an AOV;
            "normal": Cycles' normal pass); their passes are switched off again after it,
            so the many passes of the occlusion search cost nothing more.
    """
    scene = bpy.context.scene
    vl = scene.view_layers[0]
    set_camera(K, width, height, world_from_cam)
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.filter_width = 0.01
    scene.cycles.pixel_filter_type = "BOX"
    _set_bounces(0, 0, 0, 0, 0)
    aov = None
    if "nocs" in maps:
        aov = vl.aovs.add()
        aov.name, aov.type = _OBJECT_AOV, "COLOR"
    vl.use_pass_normal = "normal" in maps
    vl.material_override = _maps_override() if aov is not None else _emission_override()
    vl.world_override = _plain_world()
    hidden = []
    if only is not None:
        keep = {o.name for o in only}
        for obj in scene.objects:
            if obj.type == "MESH" and obj.name not in keep and not obj.hide_render:
                obj.hide_render = True
                hidden.append(obj)
    settings = scene.render.image_settings
    settings.media_type = "MULTI_LAYER_IMAGE"
    settings.file_format = "OPEN_EXR_MULTILAYER"
    settings.color_depth = "32"
    settings.exr_codec = "ZIP"
    # Multi-part EXR fails in 5.0.1 when the pixel aspect is not 1 (fx != fy): interleave.
    settings.use_exr_interleave = True
    scene.render.filepath = exr_path
    try:
        bpy.ops.render.render(write_still=True)
    finally:
        for obj in hidden:
            obj.hide_render = False
        vl.material_override = None
        vl.world_override = None
        vl.use_pass_normal = False
        if aov is not None:
            vl.aovs.remove(aov)
    return read_label_exr(exr_path, width, height, maps)


def read_label_exr(path: str, width: int, height: int, maps: tuple[str, ...] = ()) -> LabelPass:
    """Object index and depth channels of a Blender multi-layer EXR (any part layout), and
    with `maps` the object-coordinate AOV ("nocs") and the normal pass ("normal")."""
    import OpenEXR

    channels: dict[str, np.ndarray] = {}
    with OpenEXR.File(path, separate_channels=True) as f:
        for part in f.parts:
            for name, ch in part.channels.items():
                channels[name.split(".", 1)[-1]] = np.array(ch.pixels, dtype=np.float32)
    os.remove(path)
    index = channels.get("Object Index.X", channels.get("IndexOB.X"))
    depth = channels.get("Depth.Z")
    if index is None or depth is None:
        raise RuntimeError(f"{path}: label EXR lacks the Object Index or Depth channel")
    if index.shape != (height, width):
        raise RuntimeError(f"{path}: expected {(height, width)} label pixels, got {index.shape}")
    depth[~np.isfinite(depth) | (depth >= 1e9)] = 0.0
    out = LabelPass(np.rint(index).astype(np.int32), depth)
    wanted = {"nocs": (f"{_OBJECT_AOV}.", "RGB"), "normal": ("Normal.", "XYZ")}
    for kind in maps:
        prefix, axes = wanted[kind]
        names = [prefix + a for a in axes]
        if not all(n in channels for n in names):
            raise RuntimeError(f"{path}: label EXR lacks the {kind} channels {names}")
        planes = np.stack([channels[n] for n in names], axis=-1)
        if kind == "nocs":
            out.object_coords = planes
        else:
            out.normals_world = planes
    return out


def render_rgb(
    path: str,
    K: np.ndarray,
    width: int,
    height: int,
    world_from_cam: np.ndarray,
    samples: int,
    denoise: bool,
    seed: int,
    image_format: str,
) -> None:
    """The beauty pass with the camera K at (width, height): Cycles with `samples` spp and
    reduced bounces, sRGB 8-bit to path."""
    scene = bpy.context.scene
    set_camera(K, width, height, world_from_cam)  # label passes may have changed the canvas
    scene.cycles.samples = int(samples)
    scene.cycles.seed = int(seed)
    scene.cycles.use_denoising = bool(denoise)
    scene.cycles.filter_width = 1.5
    scene.cycles.pixel_filter_type = "BLACKMAN_HARRIS"
    _set_bounces(3, 0, 0, 8, 8)
    settings = scene.render.image_settings
    settings.media_type = "IMAGE"
    if image_format == "jpg":
        settings.file_format = "JPEG"
        settings.quality = 95
    else:
        settings.file_format = "PNG"
        settings.color_depth = "8"
        settings.compression = 15
    settings.color_mode = "RGB"
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
