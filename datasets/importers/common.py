"""Parts shared by the importers: errors, the run summary, OFF models, path checks and the
output folder.

Every importer writes the dataset format of docs/design.md through `posecore.records`, and
follows one policy for the output folder (`OutputStage`):

* the import is written into a hidden sibling of --out (`.<name>.importing-<pid>`) and put in
  place by renaming it onto --out when the run ends having imported something; a run that
  raises, or imports nothing, removes that folder and leaves --out as it was (absent, or the
  earlier dataset untouched, with or without `overwrite`);
* a folder holding a dataset.json written by the same importer with the same options (the
  source root path aside) is resumed: its finished scene folders are kept (the staging folder
  starts as a hard-link copy of it), missing ones written;
* `overwrite=True` imports afresh and, on success, replaces what an earlier import wrote there
  (dataset.json, models/ and the split folders named in its dataset.json); other files in --out
  are kept;
* anything else (other options, a non-empty folder that is not a dataset) is refused before
  anything is written;
* the staging folders of a killed run (its pid gone) are removed on the next start; an earlier
  dataset that a killed run had moved aside is put back.

Every path that a source file names (an image file name in an annotation, a name in an image
list, a file found in a source folder that may be a symlink) is opened only through `inside`:
it must resolve, symlinks and ".." followed, inside the folder it is relative to; otherwise
the item is skipped with a warning naming the file that named it and the path.

Scene ids are assigned from the sorted list of candidate items before any is read, so that they
do not depend on which items turn out to be bad, and a resumed run writes the same ids.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import shutil
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from posecore import records
from posecore.records import RecordError

logger = logging.getLogger("datasets.importers")

#: Image file extensions the importers copy as they are (bytes unchanged).
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg")


class DatasetImportError(ValueError):
    """The import cannot run at all: the source is not what it should be, a requested category
    is missing, or the output folder holds something else. The message names the path."""


class OutsideRoot(DatasetImportError):
    """A path named by a source file resolves outside the folder it must stay in. The message
    names the path as written and the folder."""


def inside(root: str | os.PathLike, relative: str | os.PathLike) -> Path:
    """`root / relative`, checked to resolve inside `root`.

    Both are resolved first (symlinks and ".." followed, as the system would on opening), so an
    absolute `relative`, a `../` escape and a symlink in `root` pointing elsewhere are refused;
    `root` itself may be a symlink. The path need not exist. Returns the joined (unresolved)
    path: opening it opens the checked file (unless the tree changes in between).

    Raises:
        OutsideRoot: the path resolves outside `root` (or cannot be resolved: a symlink loop,
            a NUL byte).
    """
    root = Path(root)
    path = root / relative
    try:
        real_root, real = root.resolve(), path.resolve()
    except (OSError, RuntimeError, ValueError) as exc:  # loops, NUL bytes
        raise OutsideRoot(f"path {str(relative)!r} cannot be resolved in {root} ({exc})") from None
    if not real.is_relative_to(real_root):
        raise OutsideRoot(f"path {str(relative)!r} resolves outside {root}")
    return path


@dataclass
class Problem:
    """One per-item problem: the file at fault and what was wrong."""

    path: str
    reason: str

    def __str__(self) -> str:
        return f"{self.path}: {self.reason}"


@dataclass
class ImportSummary:
    """What one import run did.

    Attributes:
        written: scene folders written by this run.
        kept: scene folders of an earlier run with the same options, kept (resume).
        objects, labelled, unlabelled: objects in the scenes written by this run.
        skipped: items (images, scenes) not imported, each with the file at fault.
        warnings: problems that did not skip their item (e.g. an object kept unlabelled).
        dropped_objects: objects of categories that were not imported.
        removed_stale: scene folders of an earlier run that this run no longer produces.
    """

    importer: str
    out: str
    split: str
    written: int = 0
    kept: int = 0
    objects: int = 0
    labelled: int = 0
    unlabelled: int = 0
    dropped_objects: int = 0
    removed_stale: int = 0
    skipped: list[Problem] = field(default_factory=list)
    warnings: list[Problem] = field(default_factory=list)

    def skip(self, path: str | os.PathLike, reason: str) -> None:
        """Record (and log) an item that is not imported."""
        p = Problem(str(path), reason)
        self.skipped.append(p)
        logger.warning("skipped %s", p)

    def warn(self, path: str | os.PathLike, reason: str) -> None:
        """Record (and log) a problem that does not stop its item."""
        p = Problem(str(path), reason)
        self.warnings.append(p)
        logger.warning("%s", p)

    @property
    def images(self) -> int:
        """Scene folders present for this split after the run (written + kept)."""
        return self.written + self.kept

    def format(self) -> str:
        """A short human-readable summary (a few lines)."""
        lines = [
            f"c2f import {self.importer}: {self.images} image(s) in {self.out}/{self.split} "
            f"({self.written} written, {self.kept} kept from an earlier run), "
            f"{self.objects} object(s) written ({self.labelled} labelled, "
            f"{self.unlabelled} unlabelled)",
        ]
        if self.dropped_objects:
            lines.append(f"  {self.dropped_objects} object(s) of other categories not imported")
        if self.removed_stale:
            lines.append(f"  {self.removed_stale} stale scene folder(s) of an earlier run removed")
        if self.skipped:
            reasons = Counter(p.reason.split(":")[0] for p in self.skipped)
            detail = ", ".join(f"{n} {r}" for r, n in reasons.most_common())
            lines.append(f"  skipped {len(self.skipped)} item(s): {detail}")
        if self.warnings:
            lines.append(f"  {len(self.warnings)} warning(s) (items imported anyway)")
        return "\n".join(lines)


# --------------------------------------------------------------------------- OFF models


def read_off(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read an OFF mesh: vertices (N, 3) float64 in the file's units, faces (F, 3) int64.

    Accepts the header glued to the counts ("OFF8 12 0"), '#' comments, extra per-vertex
    values (colours: ignored) and polygons (fan-triangulated).

    Raises:
        ValueError: naming the file and the line at fault.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc})") from None
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines or not lines[0].startswith("OFF"):
        raise ValueError(f"{path}: not an OFF file (first line {lines[0][:20] if lines else ''!r})")
    rest = lines[0][3:].strip()
    pos = 1
    if not rest:
        if len(lines) < 2:
            raise ValueError(f"{path}: missing the vertex and face counts")
        rest, pos = lines[1], 2
    try:
        nv, nf = (int(x) for x in rest.split()[:2])
    except ValueError:
        raise ValueError(f"{path}: expected 'nvertices nfaces nedges', got {rest!r}") from None
    if len(lines) < pos + nv + nf:
        raise ValueError(
            f"{path}: expected {nv} vertices and {nf} faces, the file ends after "
            f"{len(lines) - pos} lines"
        )
    try:
        verts = np.array([[float(x) for x in ln.split()[:3]] for ln in lines[pos : pos + nv]])
    except ValueError as exc:
        raise ValueError(f"{path}: bad vertex line ({exc})") from None
    if verts.shape != (nv, 3) or not np.all(np.isfinite(verts)):
        raise ValueError(f"{path}: expected {nv} finite vertices (x y z)")
    faces: list[tuple[int, int, int]] = []
    for i, ln in enumerate(lines[pos + nv : pos + nv + nf]):
        try:
            vals = [int(x) for x in ln.split()]
        except ValueError:
            raise ValueError(f"{path}: face {i}: expected integers, got {ln!r:.60}") from None
        n = vals[0] if vals else 0
        idx = vals[1 : 1 + n]
        if n < 3 or len(idx) != n or min(idx) < 0 or max(idx) >= nv:
            raise ValueError(f"{path}: face {i}: bad polygon {ln!r:.60}")
        faces.extend((idx[0], idx[k], idx[k + 1]) for k in range(1, n - 1))
    if not faces:
        raise ValueError(f"{path}: no faces")
    return verts, np.asarray(faces, dtype=np.int64)


# --------------------------------------------------------------------------- images and masks


def read_image_file(path: Path) -> tuple[bytes, int, int]:
    """The bytes of an image file and its decoded (width, height).

    Raises:
        ValueError: the file is missing, unreadable, not png/jpg, or does not decode.
    """
    if path.suffix.lower() not in IMAGE_EXTENSIONS:
        raise ValueError(f"unsupported image type {path.suffix!r} (expected png or jpg)")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read image ({exc.strerror or exc})") from None
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise ValueError("image fails to decode")
    return data, int(img.shape[1]), int(img.shape[0])


def find_image(folder: Path, stem: str) -> Path | None:
    """The image file `stem`.<png|jpg|jpeg|JPEG...> in `folder` (any case), or None."""
    for ext in IMAGE_EXTENSIONS:
        for cand in (folder / f"{stem}{ext}", folder / f"{stem}{ext.upper()}"):
            if cand.is_file():
                return cand
    return None


def rgb_ext(source: Path) -> str:
    """Our rgb file extension for a source image: '.png' or '.jpg' (bytes are kept)."""
    return ".png" if source.suffix.lower() == ".png" else ".jpg"


# One definition each, in posecore.records (re-exported for the importers).
bbox_xywh = records.bbox_of_mask
gt_info_from_masks = records.gt_info_from_masks


def json_scalar(value: Any) -> Any:
    """A value from a .mat/.npz file as plain JSON data (numbers, strings, lists, None).

    Non-finite numbers and empty arrays become None (dataset JSON refuses NaN).
    """
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, str | bool) or value is None:
        return value
    if isinstance(value, np.ndarray):
        if value.size == 0:
            return None
        if value.dtype.kind in "US":
            return str(value.item()) if value.size == 1 else [str(v) for v in value.ravel()]
        if value.dtype.kind in "biuf":
            return (
                json_scalar(value.item())
                if value.size == 1
                else [json_scalar(v) for v in value.ravel().tolist()]
            )
        return None
    if isinstance(value, np.generic):
        return json_scalar(value.item())
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value) if np.isfinite(value) else None
    return None


# --------------------------------------------------------------------------- output folder


_STAGING_RE = r"\.{name}\.(importing|replaced)-(\d+)"


class OutputStage:
    """The output folder of one import run: checked when made, written through `writing`.

    Making one checks --out (nothing is written but the recovery of a killed run, below):

    * absent, or an empty folder: a fresh import;
    * holding a dataset.json of the same importer and options ("root" entries aside: a moved
      source is still the same source): resumed, `splits` holds its split statistics;
    * with `overwrite`, any earlier dataset: imported afresh, replaced on success;
    * else refused (DatasetImportError naming the file).

    Before that, what a killed run of ours left beside --out is cleared: staging folders
    `.<name>.importing-<pid>` whose process is gone are removed, and a `.<name>.replaced-<pid>`
    (an earlier dataset moved aside in the last step of a run) is put back when --out is
    missing, else removed. Only one import should write a given --out at a time, and --out
    must be renameable within its parent folder (not a mount point).
    """

    def __init__(self, out: str | os.PathLike, config: dict[str, Any], overwrite: bool):
        self.out = Path(out)
        # Where the dataset folder really is (a symlinked --out is followed): the staging
        # folder is its sibling, on the same filesystem, so that the final rename is atomic.
        self.target = Path(os.path.realpath(self.out))
        _recover_killed_runs(self.target)
        self.splits, self._replaced = _check_output(self.out, config, overwrite)

    @contextlib.contextmanager
    def writing(self, summary: ImportSummary) -> Iterator[Path]:
        """Yield the staging folder to write the whole dataset into.

        It starts as a copy of an existing --out (hard links where the filesystem allows; the
        importers replace files, never write into them, so --out is not changed through the
        links) without the parts an overwrite replaces. When the block ends and
        `summary.images` > 0, the staging folder is renamed onto --out (an existing --out is
        moved aside first and removed after). When the block raises, or imported nothing,
        the staging folder and any parent folders made for it are removed and --out is left as
        it was.
        """
        parent = self.target.parent
        made = [d for d in (parent, *parent.parents) if not d.exists()]
        work = parent / f".{self.target.name}.importing-{os.getpid()}"
        committed = False
        try:
            parent.mkdir(parents=True, exist_ok=True)
            if work.exists():  # left by a dead process that had our pid
                shutil.rmtree(work)
            if self.target.is_dir():
                skip = self._replaced

                def ignore(folder: str, names: list[str]) -> set[str]:
                    return skip & set(names) if Path(folder) == self.target else set()

                shutil.copytree(
                    self.target, work, symlinks=True, ignore=ignore, copy_function=_link_or_copy
                )
            else:
                work.mkdir()
            yield work
            if summary.images > 0:
                self._commit(work)
                committed = True
        finally:
            if not committed:
                shutil.rmtree(work, ignore_errors=True)
                for d in made:  # innermost first
                    with contextlib.suppress(OSError):
                        d.rmdir()

    def _commit(self, work: Path) -> None:
        target = self.target
        if not os.path.lexists(target):
            os.rename(work, target)
            return
        aside = target.with_name(f".{target.name}.replaced-{os.getpid()}")
        os.rename(target, aside)
        try:
            os.rename(work, target)
        except BaseException:
            os.rename(aside, target)
            raise
        shutil.rmtree(aside, ignore_errors=True)


def _check_output(out: Path, config: dict[str, Any], overwrite: bool) -> tuple[dict, set[str]]:
    """(split statistics of an earlier import to resume ({} if none), names in `out` that this
    run replaces (dataset.json, models/, the recorded splits with `overwrite`; none else))."""
    info_path = out / "dataset.json"
    if not out.exists():
        return {}, set()
    if not out.is_dir():
        raise DatasetImportError(f"{out}: --out exists and is not a folder")
    if not info_path.exists():
        if any(out.iterdir()):
            raise DatasetImportError(
                f"{out}: --out is not empty and holds no dataset.json; "
                "choose an empty or new folder"
            )
        return {}, set()
    try:
        old = records.read_dataset_info(out)
        old_gen = old.generator if isinstance(old.generator, dict) else {}
    except RecordError as exc:
        if not overwrite:
            raise DatasetImportError(f"{exc}; use --overwrite to replace it") from None
        old_gen = {}
    splits = old_gen.get("splits") if isinstance(old_gen.get("splits"), dict) else {}
    if overwrite:
        # Only child folders of out listed as splits (never a crafted "..", nor a symlink).
        recorded = {str(n) for n in splits}
        names = {
            p.name
            for p in out.iterdir()
            if p.name in recorded and p.is_dir() and not p.is_symlink()
        }
        return {}, {"dataset.json", "models", *names}

    def strip(c: Any) -> Any:
        return {k: v for k, v in c.items() if "root" not in k} if isinstance(c, dict) else c

    if strip(old_gen.get("config")) != strip(config):
        raise DatasetImportError(
            f"{info_path}: written by another import ({old_gen.get('name', '?')}, options "
            f"{strip(old_gen.get('config'))}); this run has {strip(config)}. "
            "Use a new --out or --overwrite"
        )
    return dict(splits), set()


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # a leftover under our pid is from a dead process
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # e.g. another user's process: alive
        return True
    return True


def _recover_killed_runs(target: Path) -> None:
    """Clear what killed runs of ours left beside `target` (see OutputStage)."""
    parent = target.parent
    if not parent.is_dir():
        return
    pattern = re.compile(_STAGING_RE.format(name=re.escape(target.name)))
    stale: dict[str, list[Path]] = {"importing": [], "replaced": []}
    for p in sorted(parent.iterdir()):
        m = pattern.fullmatch(p.name)
        if m and p.is_dir() and not p.is_symlink() and not _alive(int(m[2])):
            stale[m[1]].append(p)
    for p in stale["replaced"]:
        if not os.path.lexists(target):
            os.rename(p, target)
            logger.warning("%s: put back from %s, left by an interrupted import", target, p.name)
        else:
            shutil.rmtree(p, ignore_errors=True)
    for p in stale["importing"]:
        shutil.rmtree(p, ignore_errors=True)


def existing_scene(out: Path, split: str, scene_id: int) -> bool:
    """A finished scene folder exists (scene_transaction makes it appear only when complete)."""
    return (records.scene_dir(out, split, scene_id) / "scene_camera.json").is_file()


def remove_stale_scenes(out: Path, split: str, keep: set[int]) -> int:
    """Delete scene folders of `split` whose id is not in `keep`; return how many."""
    base = Path(out) / split
    if not base.is_dir():
        return 0
    n = 0
    for p in base.iterdir():
        if p.is_dir() and p.name.isdigit() and int(p.name) not in keep:
            shutil.rmtree(p)
            n += 1
    return n


def progress(iterable, total: int | None, desc: str):
    """A tqdm progress bar on stderr (off when stderr is not a terminal)."""
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit="img", disable=None, leave=False)


def check_split(split: str) -> None:
    """The split rule of every command (posecore.records.check_split_name), as bad input."""
    try:
        records.check_split_name(split)
    except ValueError as exc:
        raise DatasetImportError(str(exc)) from None
