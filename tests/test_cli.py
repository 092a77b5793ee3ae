"""The `xhand` command line, run as a user would, in a subprocess."""

import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import TABLE1
from PIL import Image

from xhand_mjx import hands


def xhand(*args, check=True):
    exe = Path(sys.executable).parent / "xhand"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "xhand_mjx.cli"]
    result = subprocess.run(cmd + [str(a) for a in args], capture_output=True, text=True, timeout=300, check=False)
    if check:
        assert result.returncode == 0, result.stderr
    return result


def test_hands_list():
    out = xhand("hands", "list").stdout
    for name, dof in TABLE1.items():
        line = next(line for line in out.splitlines() if line.startswith(name + " "))
        assert "(" + ",".join(map(str, dof)) + ")" in line
        assert f" {sum(dof)} " in line


def test_hands_show():
    out = xhand("hands", "show", "shadow").stdout
    assert "DoF per finger (pinky -> thumb): (4, 3, 3, 3, 5) = 18" in out
    assert out.count("coupling:") == 4


def test_hands_render_headless(tmp_path):
    png = tmp_path / "shadow.png"
    xhand("hands", "render", "shadow", "--out", png, "--size", 200)
    image = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert image.shape == (200, 200, 3)
    drawn = (image < 250).any(axis=-1).mean()
    assert 0.05 < drawn < 0.9, f"{drawn:.2f} of the picture is drawn"
    red = (image[..., 0] > 180) & (image[..., 1] < 90) & (image[..., 2] < 90)
    blue = (image[..., 2] > 150) & (image[..., 0] < 90)
    assert red.sum() > 20 and blue.sum() > 20, "keypoints (red) and contact points (blue) are marked"


def test_hands_render_external(tmp_path, urdf_hand_files):
    urdf, mapping = urdf_hand_files
    png = tmp_path / "urdf.png"
    xhand("hands", "render", urdf, "--mapping", mapping, "--out", png, "--size", 160)
    assert png.stat().st_size > 1000


def test_hands_build_matches_committed(tmp_path):
    xhand("hands", "build", "--out", tmp_path)
    for name in TABLE1:
        for ext in (".xml", ".json"):
            committed = (hands.HANDS_DIR / f"{name}{ext}").read_text()
            assert (tmp_path / f"{name}{ext}").read_text() == committed


def test_bad_input_is_a_clear_error_not_a_traceback(tmp_path, urdf_hand_files):
    r = xhand("hands", "show", "nope", check=False)
    assert r.returncode == 2 and "error: unknown hand 'nope'" in r.stderr and "Traceback" not in r.stderr
    urdf, _ = urdf_hand_files
    bad_map = tmp_path / "map.toml"
    bad_map.write_text(
        'name = "x"\npalm_body = "base_link"\n[palm]\ncentre = [0, 0, 0]\nnormal = [0, 0, 1]\nthumb = [0, 1, 0]\n'
        '[[fingers]]\ntype = "thumb"\njoints = ["thumb_j0"]\nmiddle = { body = "nowhere" }\ntip = { body = "thumb_l1" }\n'
    )
    r = xhand("hands", "show", urdf, "--mapping", bad_map, check=False)
    assert r.returncode == 2 and "names body 'nowhere'" in r.stderr and "Traceback" not in r.stderr


def test_objects_list():
    out = xhand("objects", "list").stdout
    assert "cube_3" in out and "mug" in out
    last = out.strip().splitlines()[-1]
    assert int(last.split()[0]) >= 75


def test_objects_prepare_folder_and_show(tmp_path):
    import os

    import trimesh

    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.box(extents=(0.03, 0.04, 0.06)).export(folder / "box.stl")
    (folder / "empty.obj").write_bytes(b"")
    env = dict(os.environ, XHAND_CACHE=str(tmp_path / "cache"))
    exe = Path(sys.executable).parent / "xhand"
    small = ["--max-hulls", "4", "--max-vertices", "16", "--sdf-resolution", "20"]
    run = lambda *a: subprocess.run(
        [str(exe), *map(str, a)], capture_output=True, text=True, env=env, timeout=300, check=False
    )
    r = run("objects", "prepare", folder, *small)
    assert r.returncode == 1, r.stderr  # partial: one file skipped
    assert "prepared 1, skipped 1" in r.stdout and "empty.obj: empty file" in r.stdout
    again = run("objects", "prepare", folder, *small)
    assert "cached" in again.stdout  # the second run comes from the cache
    png = tmp_path / "box.png"
    r = run("objects", "show", folder / "box.stl", "--out", png, *small)
    assert r.returncode == 0, r.stderr
    assert Image.open(png).size[0] > 600
    r = run("objects", "show", "no_such_object", "--out", png)
    assert r.returncode == 2 and "unknown object" in r.stderr and "Traceback" not in r.stderr


def test_env_show_draws_hand_object_and_ibs(tmp_path):
    png = tmp_path / "env.png"
    out = xhand("env", "show", "--hand", "allegro", "--object", "box_7x7x3", "--latitude", 45, "--out", png).stdout
    assert "IBS points" in out and "near-object counts" in out
    assert "compiled jit(<lambda>) in " in out or "jit(<lambda>) from the compilation cache in " in out, out
    image = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert image.shape == (400, 800, 3)
    orange = (image[..., 0] > 150) & (image[..., 1] > 80) & (image[..., 1] < 170) & (image[..., 2] < 110)
    assert orange.sum() > 200, "the object is drawn"
    bad = xhand("env", "show", "--object", "no_such_thing", "--out", png, check=False)
    assert bad.returncode == 2 and "unknown object" in bad.stderr
