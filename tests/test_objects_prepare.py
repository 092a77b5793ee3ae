"""Object preparation: decomposition into fixed-shape hulls, their fit, the cache."""

import dataclasses
import itertools

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from xhand_mjx.objects.decompose import DecomposeSettings, hull_fit, reduce_hull
from xhand_mjx.objects.prepare import PrepareSettings, cache_key, prepare_builtin, prepare_folder
from xhand_mjx.objects.sdf import query

FAST = PrepareSettings(decompose=DecomposeSettings(max_hulls=6, max_vertices=24), sdf_resolution=24)


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XHAND_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_reduce_hull_keeps_inside_and_is_monotone():
    pts = trimesh.creation.icosphere(subdivisions=3, radius=0.05).vertices
    full = ConvexHull(pts).volume
    vols = []
    for v in (8, 16, 32, 64):
        sub = reduce_hull(pts, v)
        assert len(sub) <= v
        assert all(any(np.allclose(s, p) for p in pts) for s in sub[:5])  # chosen from the input
        vols.append(ConvexHull(sub).volume)
    assert all(a < b for a, b in itertools.pairwise(vols))
    assert vols[-1] / full > 0.88 and vols[0] / full > 0.3  # a sphere is the hardest case


def test_hull_fit_of_exact_hull_is_perfect():
    box = trimesh.creation.box(extents=(0.04, 0.06, 0.02))
    fit = hull_fit(box, [np.asarray(box.vertices)], samples=50_000)
    assert fit["volume_ratio"] == pytest.approx(1.0, abs=0.03)
    assert fit["coverage_2mm"] == 1.0
    shrunk = [np.asarray(box.vertices) * 0.7]  # 3, 6, 9 mm inside the faces: none covered
    assert hull_fit(box, shrunk, samples=50_000)["coverage_2mm"] == 0.0
    # z faces 1 mm inside, x and y faces 3 and 4.5 mm: covered are the z-face points that
    # project within sqrt(2^2 - 1^2) mm of the inner box's z face (corners rounded, ignored)
    squashed = [np.asarray(box.vertices) * [0.85, 0.85, 0.9]]
    a = np.sqrt(0.002**2 - 0.001**2)
    share = 2 * (0.034 + 2 * a) * (0.051 + 2 * a) / box.area
    assert hull_fit(box, squashed, samples=50_000)["coverage_2mm"] == pytest.approx(share, abs=0.01)


@pytest.mark.parametrize("name", ["l_block", "handle_u"])
def test_decomposed_builtin_meshes_fit(cache, name):
    (obj,) = prepare_builtin(settings=FAST, names=(name,), progress=False)
    h = obj.hulls
    assert h.vertices.shape == (6, 24, 3) and h.counts.shape == (6,) and h.valid.any()
    assert 0.9 <= obj.fit["volume_ratio"] <= 1.15, obj.fit
    assert obj.fit["coverage_2mm"] >= 0.99, obj.fit
    for k in range(6):
        rows = h.vertices[k]
        assert all(any(np.allclose(r, q) for q in rows[: h.counts[k]]) for r in rows[h.counts[k] :]), "padding repeats"
        if not h.valid[k]:  # filler hulls are buried inside the object
            d, _ = query(obj.sdf, rows[: h.counts[k]])
            assert (np.asarray(d) < -1e-3).all()


def test_cache_makes_the_second_run_instant_and_identical(cache):
    (first,) = prepare_builtin(settings=FAST, names=("cube_3",), progress=False)
    (again,) = prepare_builtin(settings=FAST, names=("cube_3",), progress=False)
    assert not first.from_cache and again.from_cache
    np.testing.assert_array_equal(first.hulls.vertices, again.hulls.vertices)
    # every field bit for bit, the derived ones too: an env built from fresh objects and one built
    # from cached ones must be the same program (else results differ and JAX's cache misses)
    for field in dataclasses.fields(first.sdf):
        np.testing.assert_array_equal(
            np.asarray(getattr(first.sdf, field.name)), np.asarray(getattr(again.sdf, field.name)), err_msg=field.name
        )
    other = dataclasses.replace(FAST, sdf_resolution=20)
    assert cache_key("abc", FAST) != cache_key("abc", other)
    for f in cache.rglob("*.npz"):  # a corrupt entry is rebuilt, not trusted
        f.write_bytes(b"garbage")
    (rebuilt,) = prepare_builtin(settings=FAST, names=("cube_3",), progress=False)
    assert not rebuilt.from_cache


def test_prepare_folder_skips_bad_files_only(cache, tmp_path):
    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.box(extents=(0.03, 0.03, 0.05)).export(folder / "box.stl")
    (folder / "broken.obj").write_text("v 0 0 0\nnot a face\n")
    objs, skipped = prepare_folder(folder, FAST, progress=False)
    assert [o.name for o in objs] == ["box"]
    assert [s.path.name for s in skipped] == ["broken.obj"] and skipped[0].reason


def test_refinement_splits_a_thin_ring_until_it_fits():
    """A 3 mm walled ring: CoACD's 8 parts fill its bore (the cut-off fails, trimmed or not),
    the refinement keeps splitting the part whose split empties most space until the union fits."""
    from xhand_mjx.objects.decompose import decompose, fit_ok

    ring = trimesh.creation.annulus(r_min=0.027, r_max=0.030, height=0.02, sections=64)
    coarse = decompose(ring, DecomposeSettings(max_hulls=8, max_vertices=32))
    assert not fit_ok(hull_fit(ring, coarse.hulls, samples=50_000)), "the precondition: 8 hulls are too few"
    refined = decompose(ring, DecomposeSettings(max_hulls=32, max_vertices=32))
    n = int(refined.valid.sum())
    assert 8 < n <= 32 and refined.vertices.shape == (32, 32, 3)
    fit = hull_fit(ring, refined.hulls, samples=100_000)
    assert fit_ok(fit), fit


def test_stack_hulls_pads_to_the_largest_count_of_the_set():
    from xhand_mjx.objects.decompose import Hulls, pad_hulls, stack_hulls

    cube = np.asarray(trimesh.creation.box(extents=(0.02, 0.02, 0.02)).vertices)
    one = pad_hulls([cube], 8, 16, np.zeros(3))
    three = pad_hulls([cube, cube + 0.02, cube - 0.02], 8, 16, np.zeros(3))
    batch = stack_hulls([one, three])
    assert batch.vertices.shape == (2, 3, 16, 3) and batch.valid.tolist() == [[True, False, False], [True] * 3]
    np.testing.assert_array_equal(batch.vertices[1], three.vertices[:3])
    with pytest.raises(ValueError, match="max_vertices"):
        stack_hulls([one, pad_hulls([cube], 8, 8, np.zeros(3))])
    assert isinstance(batch, Hulls)


def test_cli_defaults_are_the_library_defaults():
    from xhand_mjx import cli
    from xhand_mjx.objects.decompose import DEFAULT_MAX_HULLS, DEFAULT_MAX_VERTICES

    assert (cli.objects.DEFAULT_HULLS, cli.objects.DEFAULT_VERTICES) == (DEFAULT_MAX_HULLS, DEFAULT_MAX_VERTICES)
