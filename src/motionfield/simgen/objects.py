"""Object shapes: a registry of procedural families plus families read from mesh folders.

A family draws a :class:`Shape` (triangle mesh in metres, centred on its bounding-box centre, largest dimension
within the configured size range). Procedural families are registered with :func:`register_family`; a folder of
meshes becomes the family ``mesh:<folder name>`` (:class:`MeshFolderFamily`, built by :func:`load_mesh_folder`).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Protocol

import numpy as np

if TYPE_CHECKING:
    import trimesh

log = logging.getLogger(__name__)


def _tm():
    """trimesh, imported on first use (validating a config only needs the family names, not trimesh)."""
    import trimesh

    return trimesh


MESH_SUFFIXES: tuple[str, ...] = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")
# Errors trimesh raises for a file it cannot parse; anything else is a bug and propagates.
_LOAD_ERRORS = (ValueError, OSError, KeyError, IndexError, NotImplementedError, EOFError)


class MeshFolderError(FileNotFoundError):
    """A configured mesh folder is missing or holds no usable mesh."""


@dataclass
class Shape:
    """A triangle mesh: ``vertices * scale`` are metres, centred on the bounding-box centre.

    Attributes:
        vertices: (V,3) float64 in the shape's own unit (metres when ``scale == 1``).
        faces: (F,3) int64.
        scale: metres per vertex unit (a mesh-folder shape keeps its unit-size vertices so that its ray-casting
            structure is reused across sizes).
        key: identity of ``vertices/faces`` for caching (None = drawn fresh, not cached).
    """

    vertices: np.ndarray
    faces: np.ndarray
    scale: float = 1.0
    key: tuple | None = None

    @property
    def vertices_m(self) -> np.ndarray:
        """(V,3) float64 metres."""
        return self.vertices * self.scale

    @property
    def radius_m(self) -> float:
        """Bounding-sphere radius about the origin (the bounding-box centre), metres."""
        return float(np.linalg.norm(self.vertices, axis=1).max() * self.scale)

    @property
    def extents_m(self) -> np.ndarray:
        """(3,) bounding-box size, metres."""
        return np.ptp(self.vertices, axis=0) * self.scale


class Family(Protocol):
    name: str

    def sample(self, rng: np.random.Generator, size_m: tuple[float, float]) -> Shape: ...


# ----------------------------------------------------------------------------------------------------------------
# Validation
# ----------------------------------------------------------------------------------------------------------------

def mesh_problem(mesh: trimesh.Trimesh, *, min_aspect: float = 1e-3) -> str | None:
    """Why ``mesh`` cannot be ray cast as a solid object (None = usable). Degenerate faces must be removed first.

    Rejected: no triangles, non-finite vertices, zero surface area, a bounding box flat in some dimension
    (smallest extent below ``min_aspect`` of the largest), a closed mesh with zero volume.
    """
    if len(mesh.faces) == 0:
        return "no triangles"
    if not np.isfinite(mesh.vertices).all():
        return "non-finite vertex coordinates"
    if not mesh.area > 0.0:
        return "zero surface area"
    ext = mesh.extents
    if not ext.min() > min_aspect * ext.max():
        return f"flat (bounding box {np.round(ext, 6).tolist()})"
    if mesh.is_watertight and not abs(mesh.volume) > (min_aspect * ext.max()) ** 3:
        return "closed mesh with zero volume"
    return None


def clean(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Drop zero-area faces and unreferenced vertices (in place); return ``mesh``."""
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    return mesh


def _centred(mesh: trimesh.Trimesh) -> np.ndarray:
    v = np.asarray(mesh.vertices, dtype=np.float64)
    lo, hi = v.min(axis=0), v.max(axis=0)
    return v - (lo + hi) / 2.0


def _fit_size(mesh: trimesh.Trimesh, size_m: tuple[float, float]) -> Shape:
    """Centre on the bounding box and scale uniformly so the largest dimension lies in ``size_m``."""
    v = _centred(mesh)
    largest = float(np.ptp(v, axis=0).max())
    target = float(np.clip(largest, size_m[0], size_m[1]))
    return Shape(vertices=v * (target / largest), faces=np.asarray(mesh.faces, dtype=np.int64))


# ----------------------------------------------------------------------------------------------------------------
# Procedural families
# ----------------------------------------------------------------------------------------------------------------

FamilyFactory = Callable[[np.random.Generator, tuple[float, float]], "trimesh.Trimesh"]
_FACTORIES: dict[str, FamilyFactory] = {}


def register_family(name: str) -> Callable[[FamilyFactory], FamilyFactory]:
    """Register ``factory(rng, size_m) -> trimesh.Trimesh`` (metres) as the procedural family ``name``."""

    def deco(fn: FamilyFactory) -> FamilyFactory:
        if name in _FACTORIES:
            raise ValueError(f"object family {name!r} registered twice")
        _FACTORIES[name] = fn
        return fn

    return deco


@dataclass
class ProceduralFamily:
    """A registered factory; every draw is rescaled into the size range and validated (redrawn if degenerate)."""

    name: str
    factory: FamilyFactory
    max_tries: int = 20

    def sample(self, rng: np.random.Generator, size_m: tuple[float, float]) -> Shape:
        for _ in range(self.max_tries):
            mesh = clean(self.factory(rng, size_m))
            if mesh_problem(mesh) is None:
                return _fit_size(mesh, size_m)
        raise RuntimeError(f"object family {self.name!r} drew {self.max_tries} degenerate meshes in a row")


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniformly random rotation matrix (3,3) from a normalised Gaussian quaternion."""
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _placed(mesh: trimesh.Trimesh, R: np.ndarray | None = None, t=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = t
    return mesh.apply_transform(T)


def _concat(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    # Union by concatenation: overlapping parts are fine for first-hit ray casting.
    return _tm().util.concatenate(parts)


@register_family("box")
def _box(rng, size_m):
    return _tm().creation.box(extents=rng.uniform(*size_m, size=3))


@register_family("cylinder")
def _cylinder(rng, size_m):
    return _tm().creation.cylinder(radius=_u(rng, *size_m) / 2, height=_u(rng, *size_m), sections=32)


@register_family("capsule")
def _capsule(rng, size_m):
    d = _u(rng, size_m[0], 0.6 * size_m[1])
    length = _u(rng, max(d, size_m[0]), size_m[1])
    return _tm().creation.capsule(height=max(length - d, 1e-3), radius=d / 2, count=[24, 24])


@register_family("ellipsoid")
def _ellipsoid(rng, size_m):
    m = _tm().creation.icosphere(subdivisions=3, radius=0.5)
    m.apply_scale(rng.uniform(*size_m, size=3))
    return m


@register_family("cone")
def _cone(rng, size_m):
    return _tm().creation.cone(radius=_u(rng, *size_m) / 2, height=_u(rng, *size_m), sections=32)


@register_family("torus")
def _torus(rng, size_m):
    outer = _u(rng, *size_m) / 2  # R + r
    ratio = _u(rng, 0.15, 0.5)  # r / R
    major = outer / (1 + ratio)
    return _tm().creation.torus(major_radius=major, minor_radius=ratio * major, major_sections=32,
                                  minor_sections=16)


@register_family("hull")
def _hull(rng, size_m):
    pts = rng.uniform(-0.5, 0.5, size=(int(rng.integers(8, 31)), 3)) * rng.uniform(*size_m, size=3)
    return _tm().convex.convex_hull(pts)


_PRIMITIVES = ("box", "cylinder", "capsule", "ellipsoid", "cone")


@register_family("composite")
def _composite(rng, size_m):
    """2-3 primitives, the later ones centred inside the first one's bounding box, randomly rotated."""
    half = (size_m[0] / 2, size_m[1] / 2)
    first = _FACTORIES[_PRIMITIVES[int(rng.integers(len(_PRIMITIVES)))]](rng, half)
    parts = [_placed(first, random_rotation(rng))]
    ext = parts[0].extents
    for _ in range(int(rng.integers(1, 3))):
        prim = _FACTORIES[_PRIMITIVES[int(rng.integers(len(_PRIMITIVES)))]](rng, half)
        parts.append(_placed(prim, random_rotation(rng), rng.uniform(-0.5, 0.5, size=3) * ext))
    return _concat(parts)


@register_family("pen")
def _pen(rng, size_m):
    """Thin cylinder body with a conical tip along +z."""
    d = _u(rng, 0.008, 0.02)
    body = _u(rng, max(size_m[0], 0.08), max(size_m[0], min(size_m[1], 0.18)))
    tip = _u(rng, 0.01, 0.03)
    parts = [_tm().creation.cylinder(radius=d / 2, height=body, sections=20),
             _placed(_tm().creation.cone(radius=d / 2, height=tip, sections=20), t=(0, 0, body / 2))]
    if rng.random() < 0.5:  # clip of a pen cap
        clip = _tm().creation.box(extents=(0.003, 0.006, 0.35 * body))
        parts.append(_placed(clip, t=(d / 2 + 0.0015, 0, -0.25 * body)))
    return _concat(parts)


@register_family("plate")
def _plate(rng, size_m):
    """Thin box or disc (4-15 mm thick)."""
    thick = _u(rng, 0.004, 0.015)
    if rng.random() < 0.5:
        return _tm().creation.box(extents=(_u(rng, *size_m), _u(rng, *size_m), thick))
    return _tm().creation.cylinder(radius=_u(rng, *size_m) / 2, height=thick, sections=40)


@register_family("wrench")
def _wrench(rng, size_m):
    """Flat handle with a ring head at one end and an open jaw at the other (in the xy plane)."""
    length = _u(rng, max(size_m[0], 0.10), max(size_m[0], min(size_m[1], 0.20)))
    width = _u(rng, 0.012, 0.025)
    thick = _u(rng, 0.005, 0.010)
    ring_r = _u(rng, 0.8, 1.2) * width
    parts = [_tm().creation.box(extents=(length, width, thick))]
    ring = _tm().creation.annulus(r_min=0.55 * ring_r, r_max=ring_r, height=thick, sections=32)
    parts.append(_placed(ring, t=(length / 2 + 0.7 * ring_r, 0, 0)))
    jaw = 0.9 * width
    for side in (-1.0, 1.0):
        parts.append(_placed(_tm().creation.box(extents=(1.6 * jaw, 0.45 * jaw, thick)),
                             t=(-length / 2 - 0.6 * jaw, side * 0.75 * jaw, 0)))
    return _concat(parts)


@register_family("mug")
def _mug(rng, size_m):
    """Cylinder body with a torus handle on its side."""
    d = _u(rng, max(size_m[0], 0.06), max(size_m[0], min(size_m[1], 0.11)))
    h = _u(rng, max(size_m[0], 0.07), max(size_m[0], min(size_m[1], 0.14)))
    handle_r = _u(rng, 0.25, 0.35) * h
    handle = _tm().creation.torus(major_radius=handle_r, minor_radius=_u(rng, 0.004, 0.008),
                                    major_sections=24, minor_sections=10)
    # torus lies in the xy plane; stand it up in the xz plane, on the +x side of the body
    R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    return _concat([_tm().creation.cylinder(radius=d / 2, height=h, sections=32),
                    _placed(handle, R, t=(d / 2, 0, 0))])


BUILTIN_FAMILIES: tuple[str, ...] = tuple(_FACTORIES)


# ----------------------------------------------------------------------------------------------------------------
# Mesh folders
# ----------------------------------------------------------------------------------------------------------------

@dataclass
class MeshLoadReport:
    """What :func:`load_mesh_folder` read: usable meshes, skipped files with the reason, non-watertight count."""

    used: list[str] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)
    non_watertight: int = 0


@dataclass
class MeshFolderFamily:
    """Family ``mesh:<folder>``: a uniformly chosen mesh of the folder, random size in the size range.

    ``meshes`` hold unit-size vertices (largest dimension 1, bbox-centred) so a shape's ray-casting structure is
    cached per mesh and reused for every size (see :class:`Shape`).
    """

    name: str
    meshes: list[tuple[np.ndarray, np.ndarray]]

    def sample(self, rng: np.random.Generator, size_m: tuple[float, float]) -> Shape:
        i = int(rng.integers(len(self.meshes)))
        v, f = self.meshes[i]
        return Shape(vertices=v, faces=f, scale=_u(rng, *size_m), key=(self.name, i))


def _read_mesh(path: Path) -> trimesh.Trimesh | str:
    """The file as one cleaned mesh, or the reason it is unusable."""
    try:
        mesh = _tm().load(path, force="mesh")
    except _LOAD_ERRORS as err:
        return f"unreadable ({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})"
    if not isinstance(mesh, _tm().Trimesh):
        return f"not a triangle mesh ({type(mesh).__name__})"
    return clean(mesh)


def load_mesh_folder(folder: str | Path, name: str | None = None) -> tuple[MeshFolderFamily, MeshLoadReport]:
    """Read every mesh file under ``folder`` (recursively, sorted) into a family.

    Unreadable or degenerate files are skipped and logged (reason per file, count in the report); non-watertight
    meshes are kept (first-hit ray casting does not need a closed surface) and counted.

    Raises:
        MeshFolderError: the folder does not exist, holds no mesh file, or no file is usable.
    """
    folder = Path(folder)
    name = name or f"mesh:{folder.name}"
    if not folder.is_dir():
        raise MeshFolderError(f"mesh folder {folder}: not a directory")
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
    if not files:
        raise MeshFolderError(f"mesh folder {folder}: no mesh files ({', '.join(MESH_SUFFIXES)})")
    report = MeshLoadReport()
    meshes: list[tuple[np.ndarray, np.ndarray]] = []
    for path in files:
        rel = str(path.relative_to(folder))
        mesh = _read_mesh(path)
        problem = mesh if isinstance(mesh, str) else mesh_problem(mesh)
        if problem is not None:
            report.skipped[rel] = problem
            log.warning("simgen: skipping mesh %s: %s", path, problem)
            continue
        if not mesh.is_watertight:
            report.non_watertight += 1
        v = _centred(mesh)
        meshes.append((v / float(np.ptp(v, axis=0).max()), np.asarray(mesh.faces, dtype=np.int64)))
        report.used.append(rel)
    if not meshes:
        raise MeshFolderError(f"mesh folder {folder}: none of {len(files)} mesh files is usable "
                              f"(e.g. {files[0].name}: {report.skipped[str(files[0].relative_to(folder))]})")
    log.info("simgen: %s: %d meshes (%d skipped, %d not watertight)", name, len(meshes), len(report.skipped),
             report.non_watertight)
    return MeshFolderFamily(name=name, meshes=meshes), report


def builtin_family(name: str) -> ProceduralFamily:
    if name not in _FACTORIES:
        raise KeyError(f"unknown object family {name!r}; known: {sorted(_FACTORIES)}")
    return ProceduralFamily(name=name, factory=_FACTORIES[name])
