"""Loading a user's mesh folder: unit rule, repair, refusals, nothing lost on bad files."""

import numpy as np
import pytest
import trimesh

from xhand_mjx.objects.meshio import MeshError, load_folder, load_mesh, unit_scale


def write(mesh, path):
    mesh.export(path)
    return path


@pytest.fixture(scope="module")
def mesh_folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("meshes")
    write(trimesh.creation.box(extents=(0.05, 0.03, 0.08)), d / "good_box.stl")
    write(trimesh.creation.icosphere(subdivisions=2, radius=30.0), d / "sphere_mm.ply")  # 60 mm, in mm
    cyl = trimesh.creation.cylinder(radius=0.02, height=0.1, sections=24)
    write(cyl, d / "good_cylinder.obj")
    (d / "empty.obj").write_bytes(b"")
    (d / "notes.obj").write_text("this is not a mesh\nat all\n")
    holed = trimesh.creation.icosphere(subdivisions=3, radius=0.04)
    holed.update_faces(np.arange(len(holed.faces)) >= 40)  # a big hole: not fillable
    write(holed, d / "open_sphere.stl")
    flat = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2], [2, 1, 0], [2, 3, 1]])
    write(flat, d / "flat.stl")
    write(trimesh.creation.box(extents=(2.0, 0.5, 0.5)), d / "two_metre.stl")
    # duplicated vertices and flipped winding: repairable
    messy = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    messy = trimesh.Trimesh(messy.triangles.reshape(-1, 3), np.arange(36).reshape(-1, 3)[:, ::-1], process=False)
    write(messy, d / "messy_box.off")
    return d


def test_unit_rule():
    assert unit_scale(0.3) == 1.0
    assert unit_scale(10.5) == 0.001
    assert unit_scale(10.5, "m") == 1.0
    with pytest.raises(MeshError):
        unit_scale(1.0, "inch")


def test_folder_reports_bad_files_and_keeps_the_rest(mesh_folder):
    loaded, skipped = load_folder(mesh_folder)
    names = sorted(m.name for m in loaded)
    assert names == ["good_box", "good_cylinder", "messy_box", "sphere_mm"]
    reasons = {s.path.name: s.reason for s in skipped}
    assert set(reasons) == {"empty.obj", "notes.obj", "open_sphere.stl", "flat.stl", "two_metre.stl"}
    assert "empty" in reasons["empty.obj"]
    assert "mesh" in reasons["notes.obj"] or "triangles" in reasons["notes.obj"]
    assert "watertight" in reasons["open_sphere.stl"]
    assert "degenerate" in reasons["flat.stl"]
    assert "too large" in reasons["two_metre.stl"] or "dm^3" in reasons["two_metre.stl"]


def test_loaded_meshes_are_metres_centred_watertight(mesh_folder):
    loaded, _ = load_folder(mesh_folder)
    by_name = {m.name: m for m in loaded}
    sphere = by_name["sphere_mm"]
    assert sphere.scale == 0.001
    assert sphere.extents.max() == pytest.approx(0.06, rel=0.02)
    messy = by_name["messy_box"]
    assert messy.repairs and messy.mesh.is_watertight and messy.volume == pytest.approx(0.04**3, rel=1e-6)
    for m in loaded:
        assert m.mesh.is_watertight and m.volume > 0
        np.testing.assert_allclose(m.mesh.center_mass, 0.0, atol=1e-9)


def test_keep_overrides_the_volume_filter(tmp_path):
    big = write(trimesh.creation.box(extents=(0.2, 0.15, 0.1)), tmp_path / "crate.stl")  # 3 dm^3
    with pytest.raises(MeshError, match="1.5 dm"):
        load_mesh(big)
    loaded, skipped = load_folder(tmp_path, keep=("crate",))
    assert [m.name for m in loaded] == ["crate"] and not skipped
