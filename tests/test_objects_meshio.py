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
    flat = trimesh.Trimesh(
        [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0], [0.1, 0.1, 0]], [[0, 1, 2], [1, 3, 2], [2, 1, 0], [2, 3, 1]]
    )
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


def box_with_a_zero_area_face(size=0.04) -> trimesh.Trimesh:
    """A closed box whose edge A-B carries a vertex M on one side only: the faces A-M-C and
    M-B-C replace A-B-C, and the zero-area face A-B-M closes the sliver, so the mesh is
    watertight and dropping that face opens it."""
    box = trimesh.creation.box(extents=(size, size, size))
    vertices, faces = np.asarray(box.vertices), [list(f) for f in box.faces]
    a, b, c = faces[0]
    m = len(vertices)
    vertices = np.vstack([vertices, 0.5 * (vertices[a] + vertices[b])])
    faces[0:1] = [[a, m, c], [m, b, c], [b, a, m]]
    return trimesh.Trimesh(vertices, faces, process=False)


def test_repair_keeps_a_watertight_mesh_that_a_step_would_open(tmp_path):
    sliver = box_with_a_zero_area_face()
    assert sliver.is_watertight
    loaded = load_mesh(write(sliver, tmp_path / "sliver.obj"))
    assert loaded.mesh.is_watertight and loaded.volume == pytest.approx(0.04**3, rel=1e-6)
    assert any("not dropped bad faces" in r for r in loaded.repairs), loaded.repairs
    # two closed boxes touching along an edge: merging their vertices would make it non-manifold
    one = trimesh.creation.box(extents=(0.04, 0.04, 0.04))
    two = one.copy().apply_translation((0.04, 0.04, 0.0))
    pair = trimesh.Trimesh(
        np.vstack([one.vertices, two.vertices]), np.vstack([one.faces, two.faces + 8]), process=False
    )
    assert pair.is_watertight
    loaded = load_mesh(write(pair, tmp_path / "pair.obj"))
    assert loaded.mesh.is_watertight and loaded.volume == pytest.approx(2 * 0.04**3, rel=1e-6)
    assert any("not merged vertices" in r for r in loaded.repairs), loaded.repairs


def test_refusals_name_the_real_defect(tmp_path):
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv nan 0 0.05\nf 1 2 3\nf 1 2 4\nf 2 3 4\nf 1 3 4\n")
    with pytest.raises(MeshError, match="1 of 4 vertices have NaN or infinite coordinates"):
        load_mesh(nan)
    bead = write(trimesh.creation.icosphere(subdivisions=2, radius=0.0005), tmp_path / "bead.stl")  # 1 mm
    with pytest.raises(MeshError, match="too small for a hand") as info:
        load_mesh(bead)
    assert "flat" not in str(info.value)
    plate = write(trimesh.creation.box(extents=(0.08, 0.06, 0.0005)), tmp_path / "plate.stl")
    with pytest.raises(MeshError, match="flat"):
        load_mesh(plate)
    crate = write(trimesh.creation.box(extents=(0.2, 0.15, 0.1)), tmp_path / "crate.stl")
    with pytest.raises(MeshError, match="--keep crate keeps it anyway"):
        load_mesh(crate)
    beam = write(trimesh.creation.box(extents=(0.8, 0.02, 0.02)), tmp_path / "beam.stl")
    with pytest.raises(MeshError, match="--keep beam keeps it anyway"):
        load_mesh(beam)


def test_dataset_layouts_give_one_object_per_folder_and_ignore_collision_parts(tmp_path):
    """Layouts as public datasets ship them: YCB (mesh.obj + collision_vhacd_raw.stl), GRAB/
    ContactDB (bunny/bunny.stl + contact0..N.stl), LIBERO (mesh.obj + name_col.obj + XML), a
    folder of several objects, and loose files at the top with a collision part beside them."""
    from xhand_mjx.objects.meshio import find_mesh_files

    box = trimesh.creation.box(extents=(0.04, 0.03, 0.02))
    layout = [
        "ycb_can/mesh.obj",
        "ycb_can/collision_vhacd_raw.stl",
        "ycb_can/textured.obj",
        "bunny/bunny.stl",
        *[f"bunny/contact{i}.stl" for i in range(6)],
        "pudding/mesh.obj",
        "pudding/pudding_col.obj",
        "boxes/small.stl",
        "boxes/large.stl",
        "boxes/part1.stl",
        "loose.stl",
        "loose_collision.stl",
        "hull_3.stl",
    ]
    for rel in layout:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        write(box, tmp_path / rel)
    (tmp_path / "pudding" / "pudding.xml").write_text("<mujoco/>")
    found = sorted(str(p.relative_to(tmp_path)) for p in find_mesh_files(tmp_path))
    assert found == [
        "boxes/large.stl",
        "boxes/small.stl",
        "bunny/bunny.stl",
        "loose.stl",
        "pudding/mesh.obj",
        "ycb_can/mesh.obj",
    ]
    loaded, skipped = load_folder(tmp_path)
    assert sorted(m.name for m in loaded) == ["bunny", "large", "loose", "pudding", "small", "ycb_can"] and not skipped
    # --glob replaces the rule: exactly what it matches
    assert [p.name for p in find_mesh_files(tmp_path, "*/contact[0-1].stl")] == ["contact0.stl", "contact1.stl"]
    assert [m.name for m in load_folder(tmp_path, glob="ycb_can/*.stl")[0]] == ["collision_vhacd_raw"]
