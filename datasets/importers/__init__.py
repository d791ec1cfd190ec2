"""Importers of real datasets into the c2f-pose dataset format (bpy-free, no torch).

`c2f import pascal3d | objectnet3d | occluded-pascal3d | bop` (datasets.importers.cli). Each
converts a dataset as its authors distribute it; nothing is downloaded. Conventions for the
PASCAL3D+ family (pixel base, principal point, frames, units, obj_ids, scene grouping) are
written once, in datasets.importers.pascal3d.

Importing this package imports no importer module: import what you use, e.g.
`from datasets.importers.pascal3d import import_pascal3d`.
"""

__all__ = [
    "bop",
    "cli",
    "common",
    "objectnet3d",
    "occluded_pascal3d",
    "pascal3d",
    "pascal3d_record",
]
