"""Loading object meshes a user names: units, repair, checks, the paper's volume filter.

Rules (each one stated once, here):

* Formats: anything trimesh reads as a triangle mesh (obj, stl, ply, off, glb/gltf); a scene is
  merged into one mesh.
* Units: metres, unless the largest extent exceeds 10 units, then millimetres (docs/method.md §3.1).
  `units="m" | "cm" | "mm"` overrides the rule.
* Repair: merge duplicate vertices, drop degenerate and duplicate faces, fill small holes, fix
  winding and normals. Repair never makes a valid mesh invalid: a step that opens a watertight
  mesh (dropping a zero-area face leaves a hole, merging two closed parts that touch along an
  edge makes it non-manifold) is not applied. A mesh that is still not watertight is refused
  (an SDF needs an inside).
* Refused: NaN or infinite vertex coordinates; fewer than 4 faces; flat (a smallest extent
  under 1 mm and under a tenth of the largest); too small (a volume under 0.1 cm^3, or every
  extent small).
* Size: the paper's filter skips objects over 1.5 dm^3, and a largest extent over 0.5 m is no
  object for a hand (`keep` names objects to keep anyway; the CLI's `--keep`).
* The mesh is re-centred so that its centre of mass (uniform density) is the origin; its
  orientation is kept.
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
from pathlib import Path

import numpy as np
import trimesh

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb", ".gltf")
MAX_VOLUME = 1.5e-3  # m^3, the paper's filter (docs/method.md §3.1)
MAX_EXTENT = 0.5  # m
MIN_VOLUME = 1e-7  # m^3 (0.1 cm^3)
MIN_THICKNESS = 1e-3  # m
FLAT_RATIO = 0.1  # a thin object is flat when its smallest extent is under this x its largest
MM_RULE_EXTENT = 10.0  # units: a larger largest extent means the file is in millimetres
UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}


class MeshError(ValueError):
    """A mesh file cannot be used; the message says why."""


@dataclasses.dataclass(frozen=True)
class LoadedMesh:
    """A usable object mesh in its own frame: metres, origin at the centre of mass."""

    name: str
    path: Path
    vertices: np.ndarray  # (V, 3) float64, m
    faces: np.ndarray  # (F, 3) int64
    scale: float  # applied to the file's units to get metres
    offset: np.ndarray  # (3,) m, subtracted after scaling (the centre of mass)
    repairs: tuple[str, ...]
    content_hash: str  # sha256 of the file bytes

    @property
    def mesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @property
    def volume(self) -> float:
        return float(self.mesh.volume)

    @property
    def extents(self) -> np.ndarray:
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)


@dataclasses.dataclass(frozen=True)
class Skipped:
    path: Path
    reason: str


def unit_scale(extent_max: float, units: str = "auto") -> float:
    """Factor from file units to metres by the unit rule (or the named unit)."""
    if units == "auto":
        return UNIT_SCALE["mm"] if extent_max > MM_RULE_EXTENT else 1.0
    if units not in UNIT_SCALE:
        raise MeshError(f"unknown units {units!r}; use auto, m, cm or mm")
    return UNIT_SCALE[units]


def _read(path: Path) -> trimesh.Trimesh:
    if path.stat().st_size == 0:
        raise MeshError("empty file")
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # noqa: BLE001 (trimesh raises many types for bad files)
        raise MeshError(f"not a readable mesh ({type(e).__name__}: {e})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise MeshError("no triangles in the file")
    return loaded


def _merge_vertices(mesh: trimesh.Trimesh) -> None:
    mesh.merge_vertices()


def _drop_bad_faces(mesh: trimesh.Trimesh) -> None:
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.update_faces(mesh.unique_faces())
    mesh.remove_unreferenced_vertices()


def repair(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, tuple[str, ...]]:
    """Merges vertices, drops degenerate and duplicate faces, fills small holes, fixes winding.
    Returns the mesh and what it did. Each of the first two steps runs on a copy and is kept
    unless it turns a watertight mesh into an open one (the step would damage a valid file)."""
    done = []
    mesh = mesh.copy()
    for step, label in ((_merge_vertices, "merged vertices"), (_drop_bad_faces, "dropped bad faces")):
        trial = mesh.copy()
        step(trial)
        if mesh.is_watertight and not trial.is_watertight:
            done.append(f"not {label}: that would open the closed mesh")
            continue
        if len(trial.vertices) != len(mesh.vertices) or len(trial.faces) != len(mesh.faces):
            done.append(
                f"{label}: {len(mesh.vertices)}->{len(trial.vertices)} vertices, "
                f"{len(mesh.faces)}->{len(trial.faces)} faces"
            )
        mesh = trial
    if not mesh.is_watertight and trimesh.repair.fill_holes(mesh):
        done.append("filled holes")
    if not mesh.is_winding_consistent or mesh.volume < 0:
        trimesh.repair.fix_normals(mesh)
        done.append("fixed winding")
    return mesh, tuple(done)


def object_name(path: Path) -> str:
    """An object's name: its file's stem, or its folder's name for a generic stem (YCB's mesh.obj)."""
    return path.stem if path.stem not in ("mesh", "model", "textured") else path.parent.name


def load_mesh(path: Path, units: str = "auto", keep_large: bool = False) -> LoadedMesh:
    """Reads, scales, repairs, checks and re-centres one mesh file; raises MeshError."""
    path = Path(path)
    if not path.is_file():
        raise MeshError("file not found")
    raw = _read(path)
    bad = int((~np.isfinite(np.asarray(raw.vertices))).any(axis=1).sum())
    if bad:
        raise MeshError(f"{bad} of {len(raw.vertices)} vertices have NaN or infinite coordinates")
    scale = unit_scale(float(raw.extents.max()), units)
    with np.errstate(invalid="ignore", divide="ignore"):  # zero-volume meshes are refused below
        mesh, repairs = repair(raw)
    if len(mesh.faces) < 4:
        raise MeshError("degenerate: fewer than 4 faces")
    if not mesh.is_watertight:
        raise MeshError("not watertight, and repair could not close it")
    mesh.apply_scale(scale)
    extents = mesh.extents
    name = object_name(path)
    sizes = f"extents {np.round(extents * 1000, 2).tolist()} mm, volume {abs(mesh.volume) * 1e6:.3f} cm^3"
    if extents.min() < MIN_THICKNESS and extents.min() < FLAT_RATIO * extents.max():
        raise MeshError(f"degenerate (flat): {sizes}")
    if extents.min() < MIN_THICKNESS or abs(mesh.volume) < MIN_VOLUME:
        raise MeshError(f"too small for a hand: {sizes} (scale {scale} applied; --units if the file is not in metres)")
    keep_hint = f"; --keep {name} keeps it anyway"
    if extents.max() > MAX_EXTENT and not keep_large:
        raise MeshError(
            f"too large for a hand: largest extent {extents.max():.2f} m (scale {scale} applied; "
            f"--units if the file is not in metres){keep_hint}"
        )
    if mesh.volume > MAX_VOLUME and not keep_large:
        raise MeshError(f"volume {mesh.volume * 1e3:.2f} dm^3 > 1.5 dm^3 (the paper's filter){keep_hint}")
    offset = np.asarray(mesh.center_mass, float)
    vertices = np.asarray(mesh.vertices, float) - offset
    return LoadedMesh(
        name=name,
        path=path,
        vertices=vertices,
        faces=np.asarray(mesh.faces, np.int64),
        scale=scale,
        offset=offset,
        repairs=repairs,
        content_hash=hashlib.sha256(path.read_bytes()).hexdigest(),
    )


# a piece of an object rather than an object: collision hulls and convex parts as datasets ship
# them beside the main mesh (YCB's collision_vhacd_raw.stl, GRAB/ContactDB's contact3.stl,
# LIBERO's *_col.obj, part2.stl, ...)
PART_NAME = re.compile(
    r"^(collision|contact|convex|hull|part|piece)(s?\d*|[_-].*)$|vhacd|[_-](col|coll|collision|convex|hull\d*|part\d+)$"
)
MAIN_STEMS = ("mesh", "textured", "model")


def is_part_file(path: Path) -> bool:
    """Whether a mesh file's name says it is a piece of an object (PART_NAME), not an object."""
    return bool(PART_NAME.search(Path(path).stem.lower()))


def find_mesh_files(folder: Path, glob: str | None = None) -> list[Path]:
    """Mesh files under `folder` (recursively), one per object:

    * a file directly in `folder` is an object unless its name says it is a part (is_part_file);
    * a subfolder is one object's folder when it holds a file named after it (bunny/bunny.stl)
      or a generic main mesh (mesh.*, textured.*, model.*): that file is the object and the
      rest of the folder (collision parts, other formats of it) is ignored; otherwise each of
      its files that is not a part is an object.

    `glob` (e.g. "*/mesh.obj", relative to `folder`) replaces the rule: exactly the mesh files
    it matches."""
    folder = Path(folder)
    if glob:
        return sorted(p for p in folder.glob(glob) if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
    files = sorted(p for p in folder.rglob("*") if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
    chosen, by_dir = [], {}
    for p in files:
        by_dir.setdefault(p.parent, []).append(p)
    for d, group in sorted(by_dir.items()):
        if d != folder:
            named = [p for p in group if p.stem == d.name] or [p for p in group if p.stem.lower() in MAIN_STEMS]
            if named:
                chosen.append(named[0])
                continue
        chosen.extend(p for p in group if not is_part_file(p))
    return chosen


def load_folder(
    folder: Path, units: str = "auto", keep: tuple[str, ...] = (), glob: str | None = None
) -> tuple[list[LoadedMesh], list[Skipped]]:
    """Loads every mesh under `folder` (find_mesh_files; `glob` overrides its rule); bad files are
    skipped with their reason, never fatal."""
    folder = Path(folder)
    if not folder.is_dir():
        raise MeshError(f"not a folder: {folder}")
    loaded, skipped = [], []
    for path in find_mesh_files(folder, glob):
        name = object_name(path)
        try:
            loaded.append(load_mesh(path, units, keep_large=name in keep))
        except MeshError as e:
            skipped.append(Skipped(path, str(e)))
    # non-mesh files that look like candidates (e.g. notes.txt) are not objects: not reported
    return loaded, skipped
