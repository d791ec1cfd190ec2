"""`c2f import objectnet3d`: ObjectNet3D, whose annotations use the PASCAL3D+ record format.

The record reader, the viewpoint conversion, the CAD table and the per-image conversion are
shared with `c2f import pascal3d` and documented there (datasets.importers.pascal3d); this
module knows only ObjectNet3D's folder layout (Annotations/<name>.mat, Images/<name>.JPEG,
CAD/off/<cls>/NN.off, Image_sets/<split>.txt) and its default viewport.
"""

from __future__ import annotations

import os
from functools import partial
from pathlib import Path

from datasets.importers.common import DatasetImportError, ImportSummary
from datasets.importers.pascal3d import (
    Item,
    Release,
    Source,
    check_split,
    import_records,
    read_list,
    relative_name,
    run_items,
)

#: ObjectNet3D toolbox default viewport (its show_pose_annotations.m).
OBJECTNET3D_VIEWPORT = 2000.0


def import_objectnet3d(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    split: str = "train",
    categories: list[str] | None = None,
    overwrite: bool = False,
) -> ImportSummary:
    """Import ObjectNet3D (same record format as PASCAL3D+; see the module docstring).

    Args:
        root: the ObjectNet3D folder (Annotations/, Images/, CAD/off/, Image_sets/).
        split: Image_sets/<split>.txt (train | val | test | ...) or "all".
        categories: category names (default: all 100); objects of other categories are not
            imported and images without any chosen object are passed over silently.

    Raises:
        DatasetImportError: as `import_pascal3d`.
    """
    root, out = Path(root), Path(out)
    check_split(split)
    missing = [d for d in ("Annotations", "Images", "CAD/off") if not (root / d).is_dir()]
    if missing:
        raise DatasetImportError(
            f"{root}: not an ObjectNet3D folder (missing {', '.join(m + '/' for m in missing)}; "
            "expected Annotations/<name>.mat, Images/<name>.JPEG and CAD/off/<cls>/NN.off)"
        )
    all_cats = sorted(p.name for p in (root / "CAD" / "off").iterdir() if p.is_dir())
    if categories is None:
        cats = all_cats
    else:
        for c in categories:
            if c not in all_cats:
                raise DatasetImportError(
                    f"{root / 'CAD' / 'off' / c}: category {c!r} is not in this release "
                    f"(available: {all_cats[:20]}{' ...' if len(all_cats) > 20 else ''})"
                )
        cats = sorted(set(categories))
    if not cats:
        raise DatasetImportError(f"{root / 'CAD' / 'off'}: no category folders")
    ann_dir = root / "Annotations"
    list_path = None
    if split == "all":
        names = sorted(p.stem for p in ann_dir.glob("*.mat"))
        source_list = "all"
    else:
        list_path = root / "Image_sets" / f"{split}.txt"
        if not list_path.is_file():
            raise DatasetImportError(
                f"{list_path}: image list of split {split!r} not found "
                "(use --split all to import every annotation file)"
            )
        names = sorted(set(read_list(list_path)))
        source_list = relative_name(list_path, root)
    items = [
        Item(n, (Source(ann_dir, f"{n}.mat", None, list_path),), (root / "Images",)) for n in names
    ]
    config = {"importer": "objectnet3d", "root": str(root.resolve()), "categories": cats}
    name = "objectnet3d"  # importer, dataset name and release ("objectnet3d_cad_unit")
    # quiet_empty: most images hold none of the chosen categories.
    release = Release(name, name, name, root, root / "CAD" / "off", OBJECTNET3D_VIEWPORT, True)
    write = partial(run_items, items)
    return import_records(release, out, split, cats, config, overwrite, source_list, write)
