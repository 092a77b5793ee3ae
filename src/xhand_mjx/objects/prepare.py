"""Preparing objects: mesh -> hulls + SDF grid, cached by content and settings.

    objs, skipped = prepare_folder("path/to/meshes")      # a user's folder
    objs = prepare_builtin(split="train")                 # the built-in set in data/objects/

Preparing the same mesh with the same settings twice is instant: the result lives in the cache
folder ($XHAND_CACHE, default ~/.cache/xhand_mjx) under a key made of the mesh file's sha256, the
settings and the cache format version.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from pathlib import Path

import numpy as np

from xhand_mjx import cache_root
from xhand_mjx.objects.decompose import DecomposeSettings, Hulls, decompose, hull_fit
from xhand_mjx.objects.meshio import LoadedMesh, MeshError, Skipped, load_folder, load_mesh
from xhand_mjx.objects.sdf import SdfGrid, build_sdf, make_grid, sdf_distance

CACHE_VERSION = 7  # 2: hulls scaled to their part volume; 3: threshold retries; 4: one retry;
# 5: no retry, refinement up to 64 hulls of 64 vertices; 6: exact inside labels, facet trimming,
# splits chosen by the phantom they remove; 7: CoACD's hulls kept only if they fit with margins
# The built-in object set (meshes + manifest.json), shipped inside the package (a wheel has it too).
BUILTIN_DIR = Path(__file__).resolve().parents[1] / "data" / "objects"
# The paper's rule for every object (docs/method.md §3.4): 0.1 kg, lateral friction 1.0.
DEFAULT_MASS = 0.1
DEFAULT_FRICTION = 1.0


@dataclasses.dataclass(frozen=True)
class PrepareSettings:
    """Every knob that changes a prepared object (all of them are part of the cache key)."""

    decompose: DecomposeSettings = DecomposeSettings()
    sdf_resolution: int = 64  # grid samples along the object's longest side
    sdf_margin: float = 0.02  # m of grid beyond the object's box on every side
    units: str = "auto"  # see meshio.unit_scale

    def key_dict(self) -> dict:
        return dataclasses.asdict(self) | {"cache_version": CACHE_VERSION}


@dataclasses.dataclass(frozen=True)
class PreparedObject:
    """An object ready for the simulator and the IBS, in its own frame (m, origin at the COM)."""

    name: str
    source: str
    vertices: np.ndarray  # (V, 3)
    faces: np.ndarray  # (F, 3)
    hulls: Hulls
    sdf: SdfGrid
    volume: float  # m^3
    mass: float  # kg
    friction: float
    fit: dict  # hull fit: volume_ratio, coverage_2mm
    seconds: float  # time it took to prepare (not to load from the cache)
    from_cache: bool = False

    @property
    def extents(self) -> np.ndarray:
        return self.vertices.max(axis=0) - self.vertices.min(axis=0)


def cache_dir() -> Path:
    return cache_root() / "objects"


def cache_key(content_hash: str, settings: PrepareSettings) -> str:
    blob = json.dumps({"mesh": content_hash, **settings.key_dict()}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:32]


def _save(path: Path, obj: PreparedObject) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(
        tmp,
        vertices=obj.vertices,
        faces=obj.faces,
        hull_vertices=obj.hulls.vertices,
        hull_counts=obj.hulls.counts,
        hull_valid=obj.hulls.valid,
        sdf_values=np.asarray(obj.sdf.values),
        sdf_origin=np.asarray(obj.sdf.origin),
        sdf_spacing=np.asarray(obj.sdf.spacing),
        sdf_extent_max=np.asarray(obj.sdf.extent_max),
        meta=np.array(
            json.dumps(
                {"name": obj.name, "source": obj.source, "volume": obj.volume, "fit": obj.fit, "seconds": obj.seconds}
            )
        ),
    )
    tmp.replace(path)  # atomic: an interrupted run never leaves a half-written entry


def _load(path: Path, mass: float, friction: float, name: str) -> PreparedObject:
    z = np.load(path)
    meta = json.loads(str(z["meta"]))
    return PreparedObject(
        name=name,
        source=meta["source"],
        vertices=z["vertices"],
        faces=z["faces"],
        hulls=Hulls(z["hull_vertices"], z["hull_counts"], z["hull_valid"]),
        sdf=make_grid(z["sdf_values"], z["sdf_origin"], float(z["sdf_spacing"])),
        volume=meta["volume"],
        mass=mass,
        friction=friction,
        fit=meta["fit"],
        seconds=meta["seconds"],
        from_cache=True,
    )


def prepare_mesh(
    mesh: LoadedMesh,
    settings: PrepareSettings = PrepareSettings(),
    mass: float = DEFAULT_MASS,
    friction: float = DEFAULT_FRICTION,
    use_cache: bool = True,
) -> PreparedObject:
    """Hulls, SDF grid and fit statistics of one loaded mesh (cached)."""
    path = cache_dir() / f"{cache_key(mesh.content_hash, settings)}.npz"
    if use_cache and path.is_file():
        try:
            return _load(path, mass, friction, mesh.name)
        except Exception:  # noqa: BLE001 (a corrupt or foreign cache entry, whatever it raises, is rebuilt)
            path.unlink(missing_ok=True)
    start = time.perf_counter()
    sdf = build_sdf(mesh.vertices, mesh.faces, settings.sdf_resolution, settings.sdf_margin)
    hulls = decompose(
        mesh.mesh, settings.decompose, interior_point=deepest_grid_point(sdf), distance=lambda p: sdf_distance(sdf, p)
    )  # fast on big meshes
    fit = hull_fit(mesh.mesh, hulls.hulls)
    obj = PreparedObject(
        name=mesh.name,
        source=str(mesh.path),
        vertices=mesh.vertices,
        faces=mesh.faces,
        hulls=hulls,
        sdf=sdf,
        volume=mesh.volume,
        mass=mass,
        friction=friction,
        fit=fit,
        seconds=time.perf_counter() - start,
    )
    if use_cache:
        _save(path, obj)
    return obj


def deepest_grid_point(sdf: SdfGrid) -> np.ndarray:
    """The grid point deepest inside the object (most negative distance)."""
    values = np.asarray(sdf.values)
    idx = np.unravel_index(int(np.argmin(values)), values.shape)
    return np.asarray(sdf.origin) + np.asarray(idx) * float(sdf.spacing)


def _progress(items, label: str, enabled: bool):
    if not enabled:
        yield from items
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn(label),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[item]}"),
        transient=True,
    ) as bar:
        task = bar.add_task(label, total=len(items), item="")
        for item in items:
            bar.update(task, item=getattr(item, "name", ""))
            yield item
            bar.advance(task)


def prepare_loaded(meshes, settings, masses=None, frictions=None, progress=True):
    """Prepares loaded meshes; a decomposition that fails skips that object only."""
    done, skipped = [], []
    for i, mesh in enumerate(_progress(list(meshes), "preparing objects", progress)):
        try:
            done.append(
                prepare_mesh(
                    mesh,
                    settings,
                    masses[i] if masses else DEFAULT_MASS,
                    frictions[i] if frictions else DEFAULT_FRICTION,
                )
            )
        except Exception as e:  # noqa: BLE001 (CoACD or the SDF failing on one odd mesh must not stop a set)
            skipped.append(Skipped(mesh.path, f"preparation failed ({type(e).__name__}: {e})"))
    return done, skipped


def prepare_folder(
    folder: Path,
    settings: PrepareSettings = PrepareSettings(),
    keep: tuple[str, ...] = (),
    progress: bool = True,
    glob: str | None = None,
) -> tuple[list[PreparedObject], list[Skipped]]:
    """Loads and prepares every mesh under `folder` (see meshio for the rules; `glob`: exactly
    the files it matches)."""
    meshes, skipped = load_folder(Path(folder), settings.units, keep, glob)
    done, failed = prepare_loaded(meshes, settings, progress=progress)
    return done, skipped + failed


def builtin_manifest(folder: Path = BUILTIN_DIR) -> list[dict]:
    path = Path(folder) / "manifest.json"
    if not path.is_file():
        raise MeshError(f"built-in object manifest not found: {path}")
    return json.loads(path.read_text())["objects"]


def prepare_builtin(
    split: str | None = None,
    settings: PrepareSettings = PrepareSettings(),
    folder: Path = BUILTIN_DIR,
    names: tuple[str, ...] = (),
    progress: bool = True,
) -> list[PreparedObject]:
    """The built-in object set (train, test or both), prepared with the manifest's mass and friction."""
    entries = [
        e
        for e in builtin_manifest(folder)
        if (split is None or e["split"] == split) and (not names or e["name"] in names)
    ]
    meshes = [load_mesh(Path(folder) / e["file"], units="m") for e in entries]
    meshes = [dataclasses.replace(m, name=e["name"]) for m, e in zip(meshes, entries)]
    done, skipped = prepare_loaded(
        meshes, settings, [e["mass"] for e in entries], [e["friction"] for e in entries], progress
    )
    if skipped:
        raise MeshError(
            "built-in objects failed to prepare: " + "; ".join(f"{s.path.name}: {s.reason}" for s in skipped)
        )
    return done
