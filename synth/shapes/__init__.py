"""Procedural shapes of the 12 PASCAL3D+ categories, and the user-mesh readers (re-exported).

`make_instance(category, seed)` assembles an object from closed primitives (boxes, cylinders,
capsules, cones, ellipsoids, tori, surfaces of revolution and convex hulls of a few points:
no boolean operations), with variation within the category in proportions and in parts (a
car is a sedan, hatchback, coupe, SUV or pickup; a chair has or lacks armrests; ...), at
realistic sizes in metres, deterministic for its seed.

Frame (the object frame of docs/design.md "Conventions", the PASCAL3D+ CAD frame): origin at
the bounding-box centre, z up, the object's front toward -y, x = y cross z. A camera on the -y
axis looking toward +y sees the front: a car's nose and grille, a screen, the front edge of a
seat. Vehicles and aeroplanes therefore run lengthwise along y (nose at -y); a dining table's
long side runs along x; a vehicle's right-hand side (seen from its driver) is -x.

Each face carries a part id; parts are material slots for the renderer, with a material kind
(synth.objects.MATERIAL_KINDS) and a base colour. Meshes stay light (a few hundred to a few
thousand faces) because scenes are rendered on the CPU. Faces are counter-clockwise seen from
outside: every piece is a closed trimesh primitive or a convex hull, placed by rigid motions
and positive scalings only (so none is mirrored).

Modules: `builder` (`make_instance` and the category registry: it imports the family
modules, none imports it), `assembly` (the assembler `_Builder`, the seeded stream and
`VARIANTS`), `primitives` (mesh primitives), `parts` (pieces several families share),
`palette` and `draws` (colours and seeded random draws), and one module per family:
`aeroplane`, `bicycle`, `boat`, `bottle`, `bus`, `car`, `diningtable`, `motorbike`,
`railway_train` (the category "train"), `seating` (chair and sofa) and `tvmonitor`.

bpy-free: numpy, scipy (convex hulls) and trimesh only.
"""

from synth.objects import (
    CATEGORIES,
    Instance,
    MeshSettings,
    UserMeshes,
    instance_surface_points,
    instance_vertices,
    list_user_meshes,
    load_user_instance,
    load_user_mesh,
    load_user_meshes,
)
from synth.shapes.builder import VARIANTS, make_instance

__all__ = [
    "CATEGORIES",
    "VARIANTS",
    "Instance",
    "MeshSettings",
    "UserMeshes",
    "instance_surface_points",
    "instance_vertices",
    "list_user_meshes",
    "load_user_instance",
    "load_user_mesh",
    "load_user_meshes",
    "make_instance",
]
