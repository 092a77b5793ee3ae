"""The built-in object set: the committed data/objects/ folder is what the code writes, and every mesh
is closed, centred, sized for a hand and described correctly by the manifest."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from xhand_mjx.objects import procedural as P
from xhand_mjx.objects.prepare import BUILTIN_DIR

OBJECTS = BUILTIN_DIR  # src/xhand_mjx/data/objects
MANIFEST = P.load_manifest(OBJECTS)
BY_NAME = {e["name"]: e for e in MANIFEST}
# one shape per family (the first of each, train before test) plus every union-built composite
SAMPLE = sorted(
    {next(s.name for s in P.SHAPES if s.family == fam) for fam in {s.family for s in P.SHAPES}}
    | {"mug", "hammer", "l_pipe", "l_boxes", "t_handle", "pipe_tee"}
)


def test_counts_names_and_rule():
    names = [e["name"] for e in MANIFEST]
    assert len(names) == len(set(names))
    assert names == P.shape_names()
    splits = [e["split"] for e in MANIFEST]
    assert splits.count("train") >= 60 and splits.count("test") >= 15
    assert set(splits) == {"train", "test"}
    data = json.loads((OBJECTS / "manifest.json").read_text())
    assert data["version"] == 1 and data["rule"] == P.RULE
    assert all(e["mass"] == 0.1 and e["friction"] == 1.0 for e in MANIFEST)
    families = {e["family"] for e in MANIFEST}
    for fam in (
        "box",
        "bar",
        "cylinder",
        "can",
        "sphere",
        "ellipsoid",
        "cone",
        "truncated_cone",
        "capsule",
        "plate",
        "ring",
        "handle",
        "bent_bar",
        "l_shape",
        "t_shape",
        "bottle",
        "polygon_prism",
        "wedge",
        "tapered_prism",
    ):
        assert fam in families
    # no stray files: the folder holds the manifest and exactly the listed meshes
    files = {p.relative_to(OBJECTS).as_posix() for p in OBJECTS.rglob("*") if p.is_file()}
    assert files == {"manifest.json"} | {e["file"] for e in MANIFEST}


def test_folder_is_small():
    total = sum(p.stat().st_size for p in OBJECTS.rglob("*") if p.is_file())
    assert total < 3_000_000


@pytest.mark.parametrize("name", [e["name"] for e in MANIFEST])
def test_mesh_file(name):
    e = BY_NAME[name]
    path = OBJECTS / e["file"]
    assert path.is_file()
    mesh = trimesh.load_mesh(path, process=False)
    assert isinstance(mesh, trimesh.Trimesh)
    assert len(mesh.vertices) == e["vertices"] and len(mesh.faces) == e["faces"]
    assert len(mesh.faces) <= P.MAX_FACES
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.is_volume
    assert mesh.volume > 0
    assert mesh.volume == pytest.approx(e["volume"], rel=1e-6)
    assert np.abs(mesh.center_mass).max() < 1e-6
    # no two vertices share a position, so merging on load keeps the mesh closed
    assert len(np.unique(mesh.vertices, axis=0)) == len(mesh.vertices)
    np.testing.assert_allclose(mesh.extents, e["extents"], atol=1.5e-6)
    x, y, z = mesh.extents
    assert z >= x - 1e-6 and x >= y - 1e-6  # the canonical frame
    assert P.check_size(mesh.extents, mesh.volume) == []
    assert 0.02 <= max(mesh.extents) <= 0.25 and min(mesh.extents) >= 0.005
    assert mesh.volume <= 1.5e-3


@pytest.mark.parametrize("name", SAMPLE)
def test_regenerates_byte_identical(name, tmp_path):
    entry = P.write_shape(name, tmp_path)
    assert entry == BY_NAME[name]
    assert (tmp_path / entry["file"]).read_bytes() == (OBJECTS / entry["file"]).read_bytes()
    v, f = P.read_obj(OBJECTS / entry["file"])
    mesh = P.make_shape(name)
    np.testing.assert_array_equal(mesh.vertices, v)
    np.testing.assert_array_equal(mesh.faces, f)


def test_manifest_bytes():
    assert P.manifest_text(MANIFEST) == (OBJECTS / "manifest.json").read_text()


def test_test_split_is_not_rescaled_train():
    """Test shapes of a training family differ in proportions from every training shape."""

    def signature(e):
        ext = np.sort(e["extents"])
        return ext / ext[-1], e["volume"] / np.prod(ext)

    train = [e for e in MANIFEST if e["split"] == "train"]
    test = [e for e in MANIFEST if e["split"] == "test"]
    for t in test:
        st, ft = signature(t)
        for r in train:
            if r["family"] != t["family"]:
                continue
            sr, fr = signature(r)
            same = np.abs(st - sr).max() < 0.03 and abs(ft / fr - 1) < 0.03
            assert not same, f"{t['name']} looks like a rescaled {r['name']}"
    held_out = {e["family"] for e in test} - {e["family"] for e in train}
    assert len(held_out) >= 8


def test_unknown_name():
    with pytest.raises(KeyError, match="unknown object"):
        P.make_shape("no_such_shape")
