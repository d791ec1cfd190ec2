"""The neural mesh memory (docs/method.md sections 2-3).

One `NeuralMesh` per category: the cuboid's geometry (posecore.cuboid), one unit feature per
vertex, and a FIFO queue of background ("clutter") features. Vertex features are not trained
by gradient: after each forward pass (and after its loss is computed against the old values)
each vertex seen in the batch moves to normalise(m C + (1 - m) mean(f)), m = 0.96 (ref), and
the batch's background features enter the queue.

Under torch.distributed every rank contributes: the per-vertex feature sums and counts are
all-reduced and the background features all-gathered (in rank order) before the update, so the
memory stays identical on all ranks (`MeshStats.all_reduce`).

`NeuralMeshBank` holds the meshes of all categories; its state_dict carries everything needed
to rebuild it (`NeuralMeshBank.from_state_dict`), geometry included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from posecore.cuboid import CuboidMesh, make_cuboid

__all__ = ["MeshStats", "NeuralMesh", "NeuralMeshBank", "grid_spacing", "neighbour_mask"]


def grid_spacing(vertices: np.ndarray | torch.Tensor, lower, upper) -> float:
    """Nominal grid spacing sqrt(surface area / V) of a cuboid sampled with V vertices."""
    ext = np.asarray(upper, float) - np.asarray(lower, float)
    area = 2.0 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
    return math.sqrt(area / len(vertices))


def neighbour_mask(vertices: torch.Tensor, radius: float) -> torch.Tensor:
    """(V, V) bool: pairs of distinct vertices closer than `radius` (length units).

    These are not used as negatives of each other in the contrastive loss: features of
    adjacent surface points are alike and should be (docs/method.md section 3). vertices (V, 3).
    """
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (V, 3), got {tuple(vertices.shape)}")
    d = torch.cdist(vertices.double(), vertices.double())
    near = d < radius
    near.fill_diagonal_(False)
    return near


@dataclass
class MeshStats:
    """One forward pass's contribution to a category's memory.

    Attributes:
        feature_sum: (V, C) sum of the features sampled at each visible vertex.
        count: (V,) how many features were summed per vertex.
        clutter: (M, C) background features; clutter_valid (M,) bool says which rows count.
    """

    feature_sum: torch.Tensor
    count: torch.Tensor
    clutter: torch.Tensor
    clutter_valid: torch.Tensor

    def all_reduce(self) -> MeshStats:
        """Sum feature_sum / count and gather clutter over all ranks (identity when
        torch.distributed is not initialised). Every rank must call it, in the same order."""
        import torch.distributed as dist

        if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1:
            return self
        fs, cnt = self.feature_sum.clone(), self.count.clone()
        dist.all_reduce(fs)
        dist.all_reduce(cnt)
        world = dist.get_world_size()
        # Every rank has the same per-rank batch size, so the gathered shapes agree.
        cl = [torch.empty_like(self.clutter) for _ in range(world)]
        va = [torch.empty_like(self.clutter_valid) for _ in range(world)]
        dist.all_gather(cl, self.clutter.contiguous())
        dist.all_gather(va, self.clutter_valid.contiguous())
        return MeshStats(fs, cnt, torch.cat(cl), torch.cat(va))


class NeuralMesh(nn.Module):
    """A category's cuboid neural mesh with its feature memory.

    Buffers (all persistent, in the state_dict):
        vertices: (V, 3) float64 cuboid vertices, object frame, the dataset's length units.
        faces: (F, 3) int64, counter-clockwise seen from outside.
        lower, upper: (3,) float64 cuboid bounds.
        vertex_features: (V, C) float32 unit vertex features C_r.
        clutter: (Q, C) float32 unit background features (FIFO queue).
        clutter_ptr: () int64 next queue slot to overwrite.
        updates: () int64 number of memory updates so far.
    """

    def __init__(
        self,
        vertices: torch.Tensor,
        faces: torch.Tensor,
        lower: torch.Tensor,
        upper: torch.Tensor,
        vertex_features: torch.Tensor,
        clutter: torch.Tensor,
    ) -> None:
        super().__init__()
        V = vertices.shape[0]
        if vertex_features.shape[0] != V or clutter.shape[1] != vertex_features.shape[1]:
            raise ValueError(
                f"vertex_features: expected ({V}, C) with clutter (Q, C), got "
                f"{tuple(vertex_features.shape)} and {tuple(clutter.shape)}"
            )
        self.register_buffer("vertices", vertices.double().clone())
        self.register_buffer("faces", faces.long().clone())
        self.register_buffer("lower", lower.double().clone())
        self.register_buffer("upper", upper.double().clone())
        self.register_buffer("vertex_features", F.normalize(vertex_features.float(), dim=1))
        self.register_buffer("clutter", F.normalize(clutter.float(), dim=1))
        self.register_buffer("clutter_ptr", torch.zeros((), dtype=torch.long))
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))

    @classmethod
    def create(
        cls,
        lower,
        upper,
        n_vertices: int,
        feature_dim: int,
        clutter_size: int,
        generator: torch.Generator,
    ) -> NeuralMesh:
        """A fresh mesh for the cuboid [lower, upper] with random unit features (seeded)."""
        mesh = make_cuboid(lower, upper, n_vertices)
        V = len(mesh.vertices)
        feats = torch.randn(V, feature_dim, generator=generator)
        clutter = torch.randn(clutter_size, feature_dim, generator=generator)
        return cls(
            torch.from_numpy(mesh.vertices),
            torch.from_numpy(mesh.faces),
            torch.as_tensor(mesh.lower),
            torch.as_tensor(mesh.upper),
            feats,
            clutter,
        )

    @property
    def num_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def feature_dim(self) -> int:
        return int(self.vertex_features.shape[1])

    @property
    def clutter_mean(self) -> torch.Tensor:
        """(C,) the background model b: the normalised mean of the clutter queue."""
        return F.normalize(self.clutter.mean(0), dim=0)

    @property
    def spacing(self) -> float:
        """Nominal vertex grid spacing (length units)."""
        return grid_spacing(self.vertices, self.lower.cpu().numpy(), self.upper.cpu().numpy())

    def cuboid(self) -> CuboidMesh:
        """The geometry as a posecore CuboidMesh (numpy, float64)."""
        verts = self.vertices.cpu().numpy()
        lower, upper = self.lower.cpu().numpy(), self.upper.cpu().numpy()
        ref = make_cuboid(lower, upper, self.num_vertices)
        if ref.vertices.shape == verts.shape and np.allclose(ref.vertices, verts):
            return ref
        raise ValueError(
            "NeuralMesh.vertices: do not match posecore.cuboid.make_cuboid for these bounds"
        )

    @torch.no_grad()
    def update(self, stats: MeshStats, momentum: float) -> None:
        """EMA update of the seen vertices and FIFO push of the valid clutter rows.

        Call after the loss of the same forward pass has been computed (the loss compares
        image features with the memory as it was).
        """
        V, C = self.vertex_features.shape
        if stats.feature_sum.shape != (V, C) or stats.count.shape != (V,):
            raise ValueError(
                f"stats: expected feature_sum ({V}, {C}) and count ({V},), got "
                f"{tuple(stats.feature_sum.shape)} and {tuple(stats.count.shape)}"
            )
        seen = stats.count > 0
        if bool(seen.any()):
            mean = stats.feature_sum[seen].float() / stats.count[seen, None].float()
            mem = self.vertex_features
            mem[seen] = F.normalize(momentum * mem[seen] + (1.0 - momentum) * mean, dim=1)
        new = stats.clutter[stats.clutter_valid].float()
        Q = self.clutter.shape[0]
        if new.shape[0] > Q:
            new = new[-Q:]
        n = new.shape[0]
        if n:
            slots = (int(self.clutter_ptr) + torch.arange(n, device=new.device)) % Q
            self.clutter[slots] = F.normalize(new, dim=1)
            self.clutter_ptr.fill_((int(self.clutter_ptr) + n) % Q)
        self.updates += 1

    def stats(
        self, features: torch.Tensor, labels: torch.Tensor, clutter: torch.Tensor, clutter_valid
    ) -> MeshStats:
        """MeshStats of one forward pass: features (N, C) at vertices labels (N,), background
        features (M, C) with clutter_valid (M,) bool. Detached, float32."""
        V, C = self.vertex_features.shape
        f = features.detach().float()
        fs = torch.zeros(V, C, dtype=torch.float32, device=f.device).index_add_(0, labels, f)
        cnt = torch.bincount(labels, minlength=V).to(torch.float32)
        return MeshStats(fs, cnt, clutter.detach().float(), clutter_valid.bool())


#: The module key of a category whose name is an attribute of nn.ModuleDict (PASCAL3D+'s
#: "train" is nn.Module.train, which ModuleDict refuses as a key) or starts with this prefix:
#: KEY_PREFIX + name. Every other category is its own key, so the state dicts of earlier
#: checkpoints ("meshes.car.vertices", ...) stay as they were.
KEY_PREFIX = "category:"
_MODULE_DICT = nn.ModuleDict()


def module_key(category: str) -> str:
    """The ModuleDict key (and state-dict name part) of a category (KEY_PREFIX)."""
    if hasattr(_MODULE_DICT, category) or category.startswith(KEY_PREFIX):
        return KEY_PREFIX + category
    return category


def category_of_key(key: str) -> str:
    """The category of a ModuleDict key: module_key's inverse."""
    return key[len(KEY_PREFIX) :] if key.startswith(KEY_PREFIX) else key


class NeuralMeshBank(nn.Module):
    """The neural meshes of all trained categories, keyed by category name (stored under
    module_key(name): "train" as "category:train")."""

    def __init__(self, meshes: dict[str, NeuralMesh]) -> None:
        super().__init__()
        for name in meshes:
            if not name or "." in name:
                raise ValueError(f"category name: expected no '.', got {name!r}")
        self.meshes = nn.ModuleDict({module_key(n): m for n, m in meshes.items()})

    @classmethod
    def create(
        cls,
        cuboids: dict[str, tuple],
        n_vertices: int,
        feature_dim: int,
        clutter_size: int,
        seed: int,
    ) -> NeuralMeshBank:
        """Fresh meshes for {category: (lower (3,), upper (3,))}, in sorted category order,
        with random unit features from `seed` (the same on every rank)."""
        g = torch.Generator().manual_seed(int(seed))
        return cls(
            {
                name: NeuralMesh.create(lo, hi, n_vertices, feature_dim, clutter_size, g)
                for name, (lo, hi) in sorted(cuboids.items())
            }
        )

    @classmethod
    def from_state_dict(cls, state: dict[str, torch.Tensor]) -> NeuralMeshBank:
        """Rebuild a bank from its state_dict (shapes and geometry come from the tensors)."""
        # sorted by category name, as create() orders them (a "category:" key sorts elsewhere)
        names = sorted({category_of_key(k.split(".")[1]) for k in state if k.startswith("meshes.")})
        if not names:
            raise ValueError("memory state: no 'meshes.<category>.*' entries")
        meshes = {}
        for n in names:
            p = f"meshes.{module_key(n)}."
            try:
                m = NeuralMesh(
                    state[p + "vertices"],
                    state[p + "faces"],
                    state[p + "lower"],
                    state[p + "upper"],
                    state[p + "vertex_features"],
                    state[p + "clutter"],
                )
            except KeyError as exc:
                raise ValueError(f"memory state: category {n!r} lacks {exc.args[0]}") from None
            meshes[n] = m
        bank = cls(meshes)
        bank.load_state_dict(state, strict=True)
        return bank

    @property
    def categories(self) -> list[str]:
        return [category_of_key(k) for k in self.meshes.keys()]

    def __getitem__(self, category: str) -> NeuralMesh:
        if category not in self:
            raise KeyError(f"category {category!r}: not in the bank {self.categories}")
        return self.meshes[module_key(category)]

    def __contains__(self, category: object) -> bool:
        return isinstance(category, str) and module_key(category) in self.meshes

    def __len__(self) -> int:
        return len(self.meshes)

    def digest(self) -> torch.Tensor:
        """(2,) float64 checksum of all memory contents (equal banks give equal digests)."""
        total = torch.zeros(2, dtype=torch.float64)
        for i, name in enumerate(self.categories):
            m = self[name]
            w = float(i + 1)
            total[0] += w * m.vertex_features.double().sum().cpu()
            total[1] += w * (m.clutter.double().sum() + m.clutter_ptr.double()).cpu()
        return total
