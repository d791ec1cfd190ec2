"""Test and benchmark fixtures with known answers, shared by tests/ and bench/ (kornia's
`testing` idea): no pytest here, no import side effects; import the module you use.

- `testing.features`: synthetic feature maps rendered from smooth vertex features at known poses.
- `testing.toydata`: a tiny rendered dataset in the dataset format (no Blender).
- `testing.box_dataset`: box datasets at known poses for the augment / occlude tests.
- `testing.presets`: the repository's presets (the tiny training preset on a dataset).
- `testing.source_datasets`: PASCAL3D+, ObjectNet3D, Occluded PASCAL3D+ and BOP folders in their
  authors' layouts, for the importer tests.
- `testing.shared`: folders made once per pytest run, shared by its xdist workers (a file lock).

Imports posecore (and train.config, in testing.presets) plus numpy, torch, scipy, opencv, trimesh.
"""

__all__ = ["box_dataset", "features", "presets", "shared", "source_datasets", "toydata"]
