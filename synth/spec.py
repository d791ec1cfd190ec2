"""Scene specs: plain data that fully determines one rendered scene (no bpy).

A spec is made by `synth.sampler` from (config, base seed, scene index, attempt) and applied by
`synth.blender`. Every field is a number, string, list or dict, so specs pickle cheaply to
worker processes and could be written to JSON. Frames: world z up (the ground plane is z = 0),
camera poses `world_from_cam` in OpenCV axes (posecore.conventions), lengths in metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class MaterialSpec:
    """A surface material.

    kind: "color" (plain Principled BSDF), "texture" (an image from the texture source, box
    mapped) or "noise" (Blender's procedural noise texture between two colours).
    """

    kind: str = "color"
    color: tuple[float, float, float] = (0.5, 0.5, 0.5)
    color2: tuple[float, float, float] = (0.2, 0.2, 0.2)
    texture_seed: int = 0
    roughness: float = 0.5
    metallic: float = 0.0
    #: texture repetitions per metre (texture and noise kinds)
    scale: float = 1.0


@dataclass
class MeshSource:
    """Where an object's geometry comes from; the worker rebuilds the mesh from it.

    kind: "builtin" (synth.shapes.make_instance(category, seed)), "user" (a mesh file under
    the user's mesh folder, `path`), or "generic" (synth.generic_shapes.make_generic(shape, seed)).
    """

    kind: str
    category: str
    seed: int = 0
    path: str = ""
    shape: str = ""
    #: user meshes: synth.objects.MeshSettings fields as JSON (axes, scale), "" = defaults
    settings: str = ""


@dataclass
class BodySpec:
    """Appearance overrides of a target's body (synth.materials.object_materials); a None
    field keeps what the scene's random slot material gives (today's look).

    The body is the object's parts of kind "paint", or its first part when it has none.
    color: plain colour (sRGB [0, 1]) of the body; palette: take the part's own hint colour
    (its family palette, synth/shapes/palette.py) instead; texture: True = an image texture
    from the texture source (`texture_seed`), False = a plain colour, None = the slot's kind;
    part_colors: False paints every part (glass, tyres, lamps...) with the body material.
    """

    color: tuple[float, float, float] | None = None
    palette: bool = False
    texture: bool | None = None
    texture_seed: int = 0
    roughness: float | None = None
    metallic: float | None = None
    part_colors: bool = True


@dataclass
class BackdropSpec:
    """A photograph shown behind the scene: a camera-facing plane `distance` metres along the
    optical axis (behind every object) that fills the frame, seen by camera rays only (no
    shadows, reflections or light on the scene), emitting the photo (sRGB) times `strength`.
    It is background (pass index 0) in the label passes.

    image: "skimage:NAME" (scikit-image's bundled photos) or an image file. The photo's crop
    has the frame's aspect ratio: `zoom` (0, 1] of the largest such crop, placed at `offset`
    (x, y in [0, 1]) of the room left around it; `flip` mirrors it left-right.
    """

    image: str
    distance: float
    zoom: float = 1.0
    offset: tuple[float, float] = (0.5, 0.5)
    flip: bool = False
    strength: float = 1.0


@dataclass
class ObjectSpec:
    """One object of the scene.

    gt_id: index in the image's scene_gt list; pass_index = gt_id + 1 (0 = background).
    world_from_obj: 4x4 row-major nested lists, metres; `scale` multiplies the mesh (occluders
    are resized; targets keep 1.0 so their labels are in the model's own units).
    """

    gt_id: int
    obj_id: int
    category: str
    instance: str
    role: str
    source: MeshSource
    world_from_obj: list[list[float]]
    scale: float = 1.0
    materials: list[MaterialSpec] = field(default_factory=list)
    #: targets: the requested occlusion level (None: uncontrolled)
    level: int | None = None
    #: occluders: the gt_id of the target they are aimed at (None: free)
    aimed_at: int | None = None
    #: occluders of the target's own category: kept at scale 1 (labelled as a target in the
    #: images where enough of it is visible)
    rigid: bool = False
    #: occluders of a ladder scene: the image (index into SceneSpec.ladder) they appear in,
    #: hidden in the others; None: in every image
    image: int | None = None
    #: targets: body appearance overrides (None: the random slot materials alone)
    body: BodySpec | None = None


@dataclass
class DropSpec:
    """How a dropped layout (layout "drop") is released and settled (config `drop`,
    synth.config.DropConfig: the same fields). levels: "search" (dropped again until the
    requested levels hold) or "measured"; max_drops: drops per layout; settle_s: simulated
    seconds allowed to come to rest; rest_speed: m/s threshold of the fastest point over
    the last frames; height: [min, max] fall in bounding radii; tilt_deg: the largest tilt
    of upright shapes at release."""

    levels: str = "search"
    max_drops: int = 12
    settle_s: float = 6.0
    rest_speed: float = 0.01
    height: tuple[float, float] = (0.1, 0.6)
    tilt_deg: float = 20.0


@dataclass
class LightSpec:
    kind: str  # "POINT" or "AREA"
    location: tuple[float, float, float]
    power_w: float
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    size: float = 0.5


@dataclass
class SceneSpec:
    """Everything one worker needs to render and label a scene."""

    scene_id: int
    seed: int
    attempt: int
    width: int
    height: int
    #: 3x3 intrinsics (pixels), row-major nested lists
    K: list[list[float]]
    world_from_cam: list[list[float]]
    objects: list[ObjectSpec]
    lights: list[LightSpec]
    hdri: str
    hdri_strength: float
    hdri_rotation: float
    template: str
    #: template surface name -> material
    surfaces: dict[str, MaterialSpec]
    samples: int
    denoise: bool
    cycles_seed: int
    truncation_margin: float
    #: texture folder for "texture" materials (None: the built-in offline set)
    textures: str | None = None
    #: exact label passes allowed for the occlusion search
    max_tries: int = 8
    #: level -> [lo, hi) occlusion bin
    bins: dict[int, tuple[float, float]] = field(default_factory=dict)
    #: a photo behind the scene (None: the template and HDRI alone)
    backdrop: BackdropSpec | None = None
    #: visible share that makes a same-category (rigid) occluder a labelled target
    same_category_min_visible: float = 0.3
    #: "stress": occluders float on the camera ray at any turn; "physical": every object stands
    #: on the ground (z = 0) in a resting pose and no two meshes interpenetrate; "drop": every
    #: object dropped onto the ground and settled by rigid-body simulation (`drop`)
    layout: str = "stress"
    #: layout "drop": how objects are released and settled (None for other layouts)
    drop: DropSpec | None = None
    #: an occlusion ladder: the requested level of every target in each image (image im_id =
    #: index), all else fixed; None: one image, the targets' own `level`s
    ladder: list[int] | None = None
    #: more camera views of the same arranged scene (config views_per_scene): world_from_cam
    #: (4x4 row-major, OpenCV axes, metres) of images 1..N-1, all with K; image 0 is
    #: `world_from_cam`, the view the occluders are searched for. Empty: one view
    views: list[list[list[float]]] = field(default_factory=list)

    def targets(self) -> list[ObjectSpec]:
        return [o for o in self.objects if o.role == "target"]

    def distractors(self) -> list[ObjectSpec]:
        return [o for o in self.objects if o.role == "distractor"]

    def image_count(self) -> int:
        """Images of the scene: one per ladder level, or one per camera view."""
        return 1 + len(self.views) if self.ladder is None else len(self.ladder)

    def camera(self, image: int) -> list[list[float]]:
        """world_from_cam of image `image` (a ladder's images share one camera)."""
        return self.world_from_cam if image == 0 or not self.views else self.views[image - 1]

    def in_image(self, obj: ObjectSpec, image: int) -> bool:
        """Whether an object appears in image `image` (targets appear in all)."""
        return obj.image is None or obj.image == image

    def requested_level(self, obj: ObjectSpec, image: int) -> int | None:
        """A target's requested level in image `image` (None: uncontrolled). The views after
        the first of a multi-view scene are uncontrolled: their occlusion is only measured
        (the occluders stand where the search put them for image 0)."""
        if self.ladder is not None:
            return self.ladder[image]
        return obj.level if image == 0 else None


@dataclass
class SceneResult:
    """What a worker reports to the parent process for progress and the summary (defined
    here, bpy-free, so that unpickling it in the parent never imports bpy)."""

    scene_id: int
    ok: bool
    reason: str = ""
    attempt: int = 0
    #: the measured level of every target in every image (a ladder: images x targets)
    levels: list[int | None] = field(default_factory=list)
    categories: dict[int, str] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    label_passes: int = 0
    #: images written (a ladder: one per level)
    images: int = 0
    #: a dropped ladder attempt: the level of the image that missed it
    failed_level: int | None = None
