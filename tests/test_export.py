"""The export to PyTorch (learn.export, xhand_mjx.torch_policy, `xhand export`): the torch actor
and adapter give the JAX networks' outputs on random observations of every built-in hand, the
files hold the parameters exactly, absent fingers stay masked, and bad folders are clear errors.
Skipped without the [torch] extra."""

import dataclasses
import json
import subprocess
import sys
import zlib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch")
safetensors_numpy = pytest.importorskip("safetensors.numpy")

from test_cli import xhand
from test_learn_networks import SMALL

from xhand_mjx import hands, torch_policy
from xhand_mjx.env.actions import keypoint_sites
from xhand_mjx.env.state import Obs
from xhand_mjx.geometry.ibs import Ibs
from xhand_mjx.learn import checkpoint
from xhand_mjx.learn.adapter import Adapter, AdapterConfig, init_adapter
from xhand_mjx.learn.export import export_run
from xhand_mjx.learn.networks import LOG_STD_MIN, NetConfig, Policy, action_mask, tokens_from_obs

# ffn differs from the width, so that two swapped layers are a shape error, not a silent mismatch
# length_scale 5 cm: the length inputs scaled as a trained run may have them
NET = dataclasses.replace(SMALL, ffn=48, length_scale=0.05)
ADAPTER = AdapterConfig(hidden=(24,))
LEARNED = "allegro"  # the hand with a learned adapter in the test run (it lacks a finger)
TOLERANCE = 1e-5  # float32 max abs difference, JAX vs torch


def hand_present(name: str) -> np.ndarray:
    """(6,) bool: the components the hand has (palm, pinky .. thumb), as its env observes."""
    hand = hands.load(name)
    return keypoint_sites(hand.model, hand)[1][::2]


def random_obs(key, present: np.ndarray, batch: int = 4, n: int = 96, nu: int = 16) -> Obs:
    """A batch of observations with random contents and the given components: random IBS
    features and slots (a third of the points not valid), keypoints (absent fingers' rows too),
    joints and up-vectors."""
    k = jax.random.split(key, 6)
    ibs = Ibs(
        features=jax.random.normal(k[0], (batch, n, 18)),
        points=jnp.zeros((batch, n, 3)),
        valid=jax.random.uniform(k[1], (batch, n)) > 1 / 3,
        slot=jax.random.randint(k[2], (batch, n), 0, 6).astype(jnp.int32),
        near_object=jnp.zeros((batch, 6), jnp.int32),
        penetrating=jnp.zeros((batch, 6), jnp.int32),
        n_cells=jnp.zeros(batch, jnp.int32),
        n_projected=jnp.zeros(batch, jnp.int32),
        n_blocks=jnp.zeros(batch, jnp.int32),
    )
    up = jax.random.normal(k[3], (batch, 3))
    return Obs(
        ibs=ibs,
        keypoints=0.05 * jax.random.normal(k[4], (batch, 12, 3)),
        keypoint_mask=jnp.broadcast_to(jnp.repeat(jnp.asarray(present), 2), (batch, 12)),
        joints=jax.random.normal(k[5], (batch, nu)),
        up=up / jnp.linalg.norm(up, axis=-1, keepdims=True),
    )


def torch_inputs(tokens) -> list:
    return [
        torch.from_numpy(np.array(x))
        for x in (tokens.points, tokens.point_slot, tokens.keypoints, tokens.present, tokens.up)
    ]


def jax_adapter(name: str) -> Adapter:
    """The learned adapter of a hand as learn.adapter.make_adapter builds it (the joint range
    of learn.adapter.HandKinematics: the actuators' control range in float32)."""
    hand = hands.load(name)
    lo, hi = np.asarray(hand.model.actuator_ctrlrange, np.float32).T
    return Adapter(nu=hand.model.nu, lo=tuple(lo.tolist()), hi=tuple(hi.tolist()), config=ADAPTER)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A run folder as xhand train leaves it (policy.json, policy.msgpack), with freshly
    initialised networks instead of trained ones, and its export."""
    folder = tmp_path_factory.mktemp("run")
    tokens = tokens_from_obs(random_obs(jax.random.PRNGKey(0), np.ones(6, bool)))
    actor = Policy(NET).init(jax.random.PRNGKey(1), tokens)
    adapter = init_adapter(jax_adapter(LEARNED), jax.random.PRNGKey(2))
    checkpoint.save_policy(
        folder,
        NET,
        actor,
        {LEARNED: adapter},
        {
            "env_steps": 5,
            "hands": ["shadow", LEARNED],
            "points": 96,
            "adapter": dataclasses.asdict(ADAPTER),
        },
    )
    written = export_run(folder, folder / "export")
    return {
        "folder": folder,
        "export": folder / "export",
        "written": written,
        "actor": actor,
        "adapter": adapter,
        "torch": torch_policy.load(folder / "export"),
    }


@pytest.mark.parametrize("name", hands.builtin_names())
def test_the_torch_actor_gives_the_jax_actor_outputs_on_every_builtin_hand(run, name):
    present = hand_present(name)
    tokens = tokens_from_obs(random_obs(jax.random.PRNGKey(zlib.crc32(name.encode())), present))
    mean, log_std = Policy(NET).apply(run["actor"], tokens)
    with torch.no_grad():
        t_mean, t_log_std, t_mask = run["torch"](*torch_inputs(tokens))
    diff = max(
        np.abs(t_mean.numpy() - np.asarray(mean)).max(),
        np.abs(t_log_std.numpy() - np.asarray(log_std)).max(),
    )
    print(f"{name}: max abs difference {diff:.2e}")
    assert t_mean.dtype == t_log_std.dtype == torch.float32
    assert diff <= TOLERANCE
    np.testing.assert_array_equal(t_mask.numpy(), np.asarray(action_mask(tokens.present)))
    assert float(np.abs(np.asarray(mean)).max()) > 1e-2  # outputs of substance, not near-zero agreement


def test_absent_fingers_are_masked_and_their_inputs_change_nothing(run):
    policy = run["torch"]
    present = np.array([True, False, True, True, False, True])  # no pinky, no index
    tokens = tokens_from_obs(random_obs(jax.random.PRNGKey(3), present))
    points, slot, keypoints, present_t, up = torch_inputs(tokens)
    with torch.no_grad():
        mean, log_std, mask = policy(points, slot, keypoints, present_t, up)
        # other keypoints of the absent fingers, other features of their points and the invalid ones
        absent_points = (slot == -1) | (slot == 1) | (slot == 4)
        assert bool(((slot == 1) | (slot == 4)).any())
        moved_points = torch.where(absent_points[..., None], 3.0 * torch.randn_like(points), points)
        moved_keypoints = keypoints.clone()
        moved_keypoints[:, [1, 4]] += torch.randn_like(keypoints[:, [1, 4]])
        again = policy(moved_points, slot, moved_keypoints, present_t, up)
    for a, b in zip((mean, log_std, mask), again):
        assert torch.equal(a, b)
    assert torch.all(mean[~mask] == 0) and torch.all(log_std[~mask] == LOG_STD_MIN)
    assert torch.all(mask.sum(1) == 37 - 12)
    greedy = torch_policy.greedy_action(mean, mask)
    assert torch.all(greedy[~mask] == 0) and torch.all(greedy.abs() <= 1)


def test_the_export_files_hold_the_parameters_and_the_config_the_run(run):
    export = run["export"]
    assert [p.name for p in run["written"]] == [
        "actor.safetensors",
        f"adapter_{LEARNED}.safetensors",
        "config.json",
    ]
    config = json.loads((export / "config.json").read_text())
    assert config["format"] == torch_policy.SUPPORTED_FORMAT
    assert NetConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in config["net"].items()}) == NET
    assert config["hands"] == ["shadow", LEARNED] and config["points"] == 96 and config["env_steps"] == 5
    assert list(config["learned_adapters"]) == [LEARNED]
    assert config["action"]["dim"] == 37 and config["action"]["fingers"]["thumb"] == [30, 36]
    reference = jax_adapter(LEARNED)
    entry = config["learned_adapters"][LEARNED]
    assert entry["nu"] == reference.nu and tuple(entry["lo"]) == reference.lo and tuple(entry["hi"]) == reference.hi
    # every leaf of the parameter trees, bit for bit, under its "/"-joined Flax path
    for tree, file in ((run["actor"], "actor.safetensors"), (run["adapter"], entry["file"])):
        saved = safetensors_numpy.load_file(str(export / file))
        leaves = {
            "/".join(k.key for k in path): np.asarray(x) for path, x in jax.tree_util.tree_flatten_with_path(tree)[0]
        }
        assert sorted(saved) == sorted(leaves)
        for name, x in leaves.items():
            np.testing.assert_array_equal(saved[name], x, err_msg=name)


def test_the_torch_adapter_gives_the_jax_adapter_joint_changes(run):
    adapter = torch_policy.load_adapter(run["export"], LEARNED)
    reference = jax_adapter(LEARNED)
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(4), 3)
    joints = jax.random.uniform(
        k1, (5, reference.nu), minval=jnp.asarray(reference.lo), maxval=jnp.asarray(reference.hi)
    )
    keypoints = 0.05 * jax.random.normal(k2, (5, 12, 3))
    displacements = ADAPTER.keypoint * jax.random.normal(k3, (5, 5, 2, 3))
    want = np.asarray(reference.apply(run["adapter"], joints, keypoints, displacements))
    with torch.no_grad():
        got = adapter(*(torch.from_numpy(np.array(x)) for x in (joints, keypoints, displacements))).numpy()
    assert np.abs(want).max() > 1e-4  # the small initial matrix still moves the joints
    assert np.abs(got - want).max() <= TOLERANCE * ADAPTER.joint_step
    with pytest.raises(torch_policy.ExportError, match="no learned adapter for shadow"):
        torch_policy.load_adapter(run["export"], "shadow")


def test_bad_run_and_export_folders_are_clear_errors(run, tmp_path):
    with pytest.raises(checkpoint.CheckpointError, match="holds no trained policy"):
        export_run(tmp_path / "none", tmp_path / "out")
    with pytest.raises(torch_policy.ExportError, match="not an export folder"):
        torch_policy.load(tmp_path)
    # a learned adapter saved under a hand it does not fit (shadow has 18 actuators, not 16)
    wrong = tmp_path / "wrong"
    checkpoint.save_policy(
        wrong,
        NET,
        run["actor"],
        {"shadow": run["adapter"]},
        {"env_steps": 1, "hands": ["shadow"], "points": 96, "adapter": dataclasses.asdict(ADAPTER)},
    )
    with pytest.raises(checkpoint.CheckpointError, match="does not fit"):
        export_run(wrong, tmp_path / "out")
    # a config.json that describes another network than its tensors
    other = tmp_path / "other"
    other.mkdir()
    for p in run["written"]:
        (other / p.name).write_bytes(p.read_bytes())
    config = json.loads((other / "config.json").read_text())
    (other / "config.json").write_text(json.dumps(config | {"net": config["net"] | {"ffn": 64}}))
    with pytest.raises(torch_policy.ExportError, match="the network needs"):
        torch_policy.load(other)
    (other / "config.json").write_text(json.dumps(config | {"format": 99}))
    with pytest.raises(torch_policy.ExportError, match="not export format"):
        torch_policy.load(other)


def test_xhand_export_writes_the_folder_and_refuses_a_missing_run(run, tmp_path):
    r = xhand("export", "--run", run["folder"], "--out", tmp_path / "exported")
    assert "config.json" in r.stdout
    for p in run["written"]:  # the same files as export_run's
        assert (tmp_path / "exported" / p.name).read_bytes() == p.read_bytes(), p.name
    r = xhand("export", "--run", tmp_path / "none", check=False)
    assert r.returncode == 2 and "holds no trained policy" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_xhand_export_of_the_shipped_policy_writes_under_runs_not_into_the_package(tmp_path):
    """--shipped exports the package's policy; its default folder is runs/shipped_NAME/export
    under the working folder, never the installed package's own folder."""
    from xhand_mjx.learn.shipped import shipped_folder

    package = shipped_folder("shadow")
    before = sorted(p.name for p in package.iterdir())
    exe = Path(sys.executable).parent / "xhand"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "xhand_mjx.cli"]
    r = subprocess.run(
        [*cmd, "export", "--shipped", "shadow"], cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False
    )
    assert r.returncode == 0, r.stderr
    exported = tmp_path / "runs" / "shipped_shadow" / "export"
    assert (exported / "config.json").is_file() and sorted(p.name for p in package.iterdir()) == before
    actor = torch_policy.load(exported)
    assert sum(t.numel() for t in actor.parameters()) > 100_000


def test_torch_and_jax_stay_apart():
    """The package imports no torch (the extra is optional), and the torch policy no JAX (it
    runs where only torch is wanted)."""
    for code in (
        (
            "import sys, xhand_mjx.cli, xhand_mjx.learn.export, xhand_mjx.learn.train; "
            "assert 'torch' not in sys.modules, 'torch imported'"
        ),
        "import sys, xhand_mjx.torch_policy; assert 'jax' not in sys.modules, 'jax imported'",
    ):
        subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=300)
