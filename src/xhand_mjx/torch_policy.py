"""The exported policy in PyTorch: the actor of learn.networks rebuilt as a torch.nn.Module.

Needs the `[torch]` extra (torch, safetensors); nothing else in xhand_mjx imports this module.
`load(folder)` reads an export folder (learn.export: `xhand export --run R`) and returns a
`TorchPolicy` in eval mode; `load_adapter(folder, hand)` the learned adapter of one hand.

The input is the JAX actor's (learn.networks.Tokens), batch-first, palm frame, metres:

- points (B, N, 13) float: IBS feature channels 0-12 of each point (geometry.ibs);
- point_slot (B, N) int: the component (0 palm, 1 pinky .. 5 thumb) of each point, -1 where the
  point is not valid;
- keypoints (B, 6, 2, 3): per component (root, centre) of the palm or (middle, tip) of a finger;
- present (B, 6) bool: the component exists (the palm always does);
- up (B, 3): world up in the palm frame.

The output is the pre-tanh Gaussian over the action (mean, log_std, each (B, 37)) and the mask
(B, 37) of the entries that exist: an absent finger's entries are mean 0 and log-std
LOG_STD_MIN, and its inputs cannot change any output (its token is masked out of attention as
in the JAX actor). The greedy action is tanh(mean) where the mask holds, else 0
(`greedy_action`); config.json's "action" says where each part lies.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import torch
from torch import nn

SUPPORTED_FORMAT = 1  # learn.export.EXPORT_FORMAT that this module reads


class ExportError(ValueError):
    """An export folder that this module cannot read (missing files, another format, tensors
    that do not fit the network config.json describes)."""


class _Params:
    """The flat parameter dict of one safetensors file, handed out by Flax path, each name at
    most once; `finish` says which names were never used (a layout mismatch)."""

    def __init__(self, tensors: dict[str, torch.Tensor], source: str):
        self.tensors, self.source, self.used = tensors, source, set()

    def get(self, name: str, shape: tuple) -> torch.Tensor:
        if name not in self.tensors:
            raise ExportError(f"{self.source} lacks the tensor {name!r}")
        t = self.tensors[name]
        if tuple(t.shape) != tuple(shape):
            raise ExportError(f"{self.source}: {name!r} is {tuple(t.shape)}, the network needs {tuple(shape)}")
        self.used.add(name)
        return t.to(torch.float32)

    def finish(self) -> None:
        unused = sorted(set(self.tensors) - self.used)
        if unused:
            raise ExportError(f"{self.source} holds tensors this network does not have: {unused[:5]}")


def _set(param: nn.Parameter, value: torch.Tensor) -> None:
    with torch.no_grad():
        param.copy_(value)


def _load_dense(layer: nn.Linear, params: _Params, prefix: str) -> None:
    """A Flax Dense (kernel (in, out), bias) into a torch Linear (weight (out, in))."""
    _set(layer.weight, params.get(f"{prefix}/kernel", (layer.in_features, layer.out_features)).T)
    _set(layer.bias, params.get(f"{prefix}/bias", (layer.out_features,)))


def _load_layer_norm(layer: nn.LayerNorm, params: _Params, prefix: str) -> None:
    _set(layer.weight, params.get(f"{prefix}/scale", layer.normalized_shape))
    _set(layer.bias, params.get(f"{prefix}/bias", layer.normalized_shape))


class MLP(nn.Module):
    """learn.networks.MLP: Linear layers with ReLU between (and after the last, if
    `final_activation`)."""

    def __init__(self, inputs: int, sizes, final_activation: bool = True):
        super().__init__()
        dims = [inputs, *sizes]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(dims))
        self.final_activation = final_activation

    def forward(self, x: torch.Tensor, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """The layers computed in `dtype` (the parameters stay float32, as in Flax's MLP)."""
        x = x.to(dtype)
        for i, layer in enumerate(self.layers):
            x = nn.functional.linear(x, layer.weight.to(dtype), layer.bias.to(dtype))
            if i < len(self.layers) - 1 or self.final_activation:
                x = torch.relu(x)
        return x

    def load_flax(self, params: _Params, prefix: str) -> None:
        for i, layer in enumerate(self.layers):
            _load_dense(layer, params, f"{prefix}/Dense_{i}")


class Attention(nn.Module):
    """flax.linen.MultiHeadDotProductAttention (self-attention, no dropout): per-head query,
    key and value projections, scaled dot products, masked entries set to the float32 minimum
    before the softmax (so a fully masked row stays finite, as in Flax), and an output
    projection."""

    def __init__(self, width: int, heads: int):
        super().__init__()
        if width % heads:
            raise ExportError(f"token width {width} is not a multiple of {heads} heads")
        self.heads, self.head_dim = heads, width // heads
        self.query, self.key, self.value, self.out = (nn.Linear(width, width) for _ in range(4))

    def forward(self, x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        b, t, w = x.shape

        def split(h):  # (B, T, W) -> (B, heads, T, head_dim)
            return h.reshape(b, t, self.heads, self.head_dim).transpose(1, 2)

        q = split(self.query(x)) / math.sqrt(self.head_dim)
        logits = q @ split(self.key(x)).transpose(-1, -2)  # (B, heads, T, T)
        logits = logits.masked_fill(~mask, torch.finfo(logits.dtype).min)
        attended = torch.softmax(logits, dim=-1) @ split(self.value(x))
        return self.out(attended.transpose(1, 2).reshape(b, t, w))

    def load_flax(self, params: _Params, prefix: str) -> None:
        w, h, d = self.heads * self.head_dim, self.heads, self.head_dim
        for name in ("query", "key", "value"):
            layer = getattr(self, name)
            _set(layer.weight, params.get(f"{prefix}/{name}/kernel", (w, h, d)).reshape(w, w).T)
            _set(layer.bias, params.get(f"{prefix}/{name}/bias", (h, d)).reshape(w))
        _set(self.out.weight, params.get(f"{prefix}/out/kernel", (h, d, w)).reshape(w, w).T)
        _set(self.out.bias, params.get(f"{prefix}/out/bias", (w,)))


class TorchPolicy(nn.Module):
    """learn.networks.Policy in PyTorch (module docstring): tokens in; mean, log_std and the
    action mask out. Built from config.json's "net" (NetConfig fields) and "action"."""

    def __init__(
        self,
        net: dict,
        action: dict,
        components: int = 6,
        point_channels: int = 13,
        length_channels: tuple[int, ...] = (0, 1, 2, 9, 10),
    ):
        super().__init__()
        self.net, self.components, self.length_channels = dict(net), components, list(length_channels)
        self.wrist = action["wrist"][1] - action["wrist"][0]
        self.finger_entries = len(action["finger_entries"])
        self.action_dim = action["dim"]
        self.log_std_min, self.log_std_max = action["log_std_range"]
        width, layers = net["width"], net["layers"]
        self.point_mlp = MLP(point_channels, net["point_mlp"])
        self.keypoint_mlp = MLP(2 * 3 + 3, net["keypoint_mlp"])
        self.project = nn.Linear(net["point_mlp"][-1] + net["keypoint_mlp"][-1], width)
        self.slot_embedding = nn.Parameter(torch.zeros(components, width))
        self.norms = nn.ModuleList(nn.LayerNorm(width, eps=1e-6) for _ in range(2 * layers + 1))
        self.attention = nn.ModuleList(Attention(width, net["heads"]) for _ in range(layers))
        self.ffn_in = nn.ModuleList(nn.Linear(width, net["ffn"]) for _ in range(layers))
        self.ffn_out = nn.ModuleList(nn.Linear(net["ffn"], width) for _ in range(layers))
        self.finger_decoder = MLP(width, [*net["decoder"], 2 * self.finger_entries], final_activation=False)
        self.palm_decoder = MLP(width, [*net["decoder"], 2 * (self.wrist + 1)], final_activation=False)
        # the JAX actor's per-point compute dtype (bfloat16 there only approximates float32)
        dtypes = {"float32": torch.float32, "bfloat16": torch.bfloat16}
        if net.get("point_dtype", "float32") not in dtypes:
            raise ExportError(f"point_dtype {net['point_dtype']!r} is none of {sorted(dtypes)}")
        self.point_dtype = dtypes[net.get("point_dtype", "float32")]

    def load_flax(self, params: _Params) -> None:
        """The actor's parameters, by their Flax paths (learn.export), into this module."""
        enc = "params/TokenEncoder_0"
        self.point_mlp.load_flax(params, f"{enc}/MLP_0")
        self.keypoint_mlp.load_flax(params, f"{enc}/MLP_1")
        _load_dense(self.project, params, f"{enc}/Dense_0")
        _set(
            self.slot_embedding,
            params.get(f"{enc}/Embed_0/embedding", tuple(self.slot_embedding.shape)),
        )
        for i in range(len(self.attention)):
            _load_layer_norm(self.norms[2 * i], params, f"{enc}/LayerNorm_{2 * i}")
            self.attention[i].load_flax(params, f"{enc}/MultiHeadDotProductAttention_{i}")
            _load_layer_norm(self.norms[2 * i + 1], params, f"{enc}/LayerNorm_{2 * i + 1}")
            # Flax names a module when it is built: Dense(width)(relu(Dense(ffn)(h))) builds the
            # outer (output) one first
            _load_dense(self.ffn_out[i], params, f"{enc}/Dense_{1 + 2 * i}")
            _load_dense(self.ffn_in[i], params, f"{enc}/Dense_{2 + 2 * i}")
        _load_layer_norm(self.norms[-1], params, f"{enc}/LayerNorm_{2 * len(self.attention)}")
        self.finger_decoder.load_flax(params, "params/MLP_0")
        self.palm_decoder.load_flax(params, "params/MLP_1")
        params.finish()

    def action_mask(self, present: torch.Tensor) -> torch.Tensor:
        """(B, action dim) bool: wrist and stop always, a finger's entries where it is present."""
        fingers = present[:, 1:].repeat_interleave(self.finger_entries, dim=1)
        always = torch.ones(present.shape[0], self.wrist, dtype=torch.bool, device=present.device)
        return torch.cat([always, fingers, always[:, :1]], dim=1)

    def _pool(self, per_point: torch.Tensor, point_slot: torch.Tensor) -> torch.Tensor:
        """(B, components, P): the max of the (non-negative) per-point features over each
        component's points, 0 for a component without points; one component at a time, so no
        (B, N, components, P) array."""
        zero = per_point.new_zeros(())
        return torch.stack(
            [torch.where((point_slot == i)[..., None], per_point, zero).amax(dim=1) for i in range(self.components)],
            dim=1,
        )

    def _scaled_lengths(self, points, keypoints):
        """The length inputs divided by the net's length_scale (m), as networks.scaled_lengths."""
        scale = float(self.net.get("length_scale", 1.0))
        if scale == 1.0:
            return points, keypoints
        per_channel = torch.ones(points.shape[-1])
        per_channel[self.length_channels] = 1.0 / scale
        return points * per_channel, keypoints / scale

    def encode(self, points, point_slot, keypoints, present, up) -> torch.Tensor:
        """(B, components, width): the token encoder's output."""
        b = keypoints.shape[0]
        per_point = self.point_mlp(points, self.point_dtype)
        pooled = self._pool(per_point, point_slot).to(torch.float32)
        kp_in = torch.cat(
            [
                keypoints.reshape(b, self.components, 6),
                up[:, None, :].expand(b, self.components, 3),
            ],
            dim=-1,
        )
        x = torch.cat([pooled, self.keypoint_mlp(kp_in)], dim=-1)
        x = torch.where(present[..., None], x, x.new_zeros(()))  # nothing of an absent slot enters
        x = self.project(x) + self.slot_embedding[None]
        attend = present[:, None, :, None] & present[:, None, None, :]  # (B, 1, T, T)
        for i in range(len(self.attention)):
            x = x + self.attention[i](self.norms[2 * i](x), attend)
            x = x + self.ffn_out[i](torch.relu(self.ffn_in[i](self.norms[2 * i + 1](x))))
        return self.norms[-1](x)

    def forward(self, points, point_slot, keypoints, present, up):
        """(mean, log_std, mask), each (B, action dim), of the tokens (module docstring)."""
        points, keypoints, up = (t.to(torch.float32) for t in (points, keypoints, up))
        points, keypoints = self._scaled_lengths(points, keypoints)
        present = present.to(torch.bool)
        tokens = self.encode(points, point_slot.to(torch.int64), keypoints, present, up)
        b, e, w = tokens.shape[0], self.finger_entries, self.wrist
        fingers = self.finger_decoder(tokens[:, 1:])  # (B, fingers, 2e)
        palm = self.palm_decoder(tokens[:, 0])  # (B, 2 (wrist + 1))
        mean = torch.cat([palm[:, :w], fingers[..., :e].reshape(b, -1), palm[:, w : w + 1]], dim=-1)
        log_std = torch.cat(
            [palm[:, w + 1 : 2 * w + 1], fingers[..., e:].reshape(b, -1), palm[:, 2 * w + 1 :]],
            dim=-1,
        )
        log_std = log_std.clamp(self.log_std_min, self.log_std_max)
        mask = self.action_mask(present)
        mean = torch.where(mask, mean, mean.new_zeros(()))
        log_std = torch.where(mask, log_std, log_std.new_full((), self.log_std_min))
        return mean, log_std, mask


def greedy_action(mean: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The action the evaluation acts with: tanh(mean) in [-1, 1] where the mask holds, else 0."""
    return torch.where(mask, torch.tanh(mean), mean.new_zeros(()))


class TorchAdapter(nn.Module):
    """learn.adapter.Adapter in PyTorch: joint changes (B, nu) rad from joints (B, nu), keypoints
    (B, 12, 3) and keypoint displacements (B, 5, 2, 3) m (pinky .. thumb; middle, tip), as the
    env has them. The displacements of an action are its entries 6-35 reshaped (B, 5, 2, 3)
    times the env's keypoint step (env.actions.ActionConfig.keypoint)."""

    def __init__(self, entry: dict):
        super().__init__()
        c = entry["config"]
        self.nu, self.joint_step, self.keypoint, self.length = (
            entry["nu"],
            c["joint_step"],
            c["keypoint"],
            entry["length"],
        )
        self.register_buffer("lo", torch.tensor(entry["lo"], dtype=torch.float32))
        self.register_buffer("hi", torch.tensor(entry["hi"], dtype=torch.float32))
        self.moves = 30  # 5 fingers x (middle, tip) x 3
        self.mlp = MLP(self.nu + 12 * 3, c["hidden"])
        self.matrix = nn.Linear(c["hidden"][-1], self.nu * self.moves)

    def load_flax(self, params: _Params) -> None:
        self.mlp.load_flax(params, "params/MLP_0")
        _load_dense(self.matrix, params, "params/Dense_0")
        params.finish()

    def forward(self, joints, keypoints, displacements):
        b = joints.shape[0]
        j = 2.0 * (joints - self.lo) / torch.clamp(self.hi - self.lo, min=1e-6) - 1.0
        dp = displacements.reshape(b, -1) / self.keypoint
        h = self.mlp(torch.cat([j, keypoints.reshape(b, -1) / self.length], dim=-1))
        w = self.matrix(h).reshape(b, self.nu, self.moves)
        return self.joint_step * torch.tanh(torch.einsum("bud,bd->bu", w, dp))


def read_config(folder: Path) -> dict:
    """config.json of an export folder; ExportError when missing or of another format."""
    path = Path(folder) / "config.json"
    if not path.is_file():
        raise ExportError(f"{path} is missing: {folder} is not an export folder (xhand export --run R)")
    try:
        config = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ExportError(f"cannot read {path}: {e}") from None
    if not isinstance(config, dict) or config.get("format") != SUPPORTED_FORMAT:
        raise ExportError(f"{path} is not export format {SUPPORTED_FORMAT}, which this code reads")
    return config


def _tensors(folder: Path, file: str) -> _Params:
    from safetensors.torch import load_file

    path = Path(folder) / file
    if not path.is_file():
        raise ExportError(f"{path} is missing")
    try:
        return _Params(load_file(str(path)), str(path))
    except Exception as e:  # noqa: BLE001  (safetensors raises its own error types on a damaged file)
        raise ExportError(f"cannot read {path}: {e}") from None


def load(folder: Path) -> TorchPolicy:
    """The actor of an export folder as a TorchPolicy (float32, CPU, eval mode)."""
    config = read_config(folder)
    tokens = config["tokens"]
    policy = TorchPolicy(
        config["net"],
        config["action"],
        len(tokens["components"]),
        tokens["point_channels"],
        tuple(tokens.get("length_channels", (0, 1, 2, 9, 10))),
    )
    policy.load_flax(_tensors(folder, config["actor"]))
    return policy.eval()


def load_adapter(folder: Path, hand: str) -> TorchAdapter:
    """The learned adapter of `hand` in an export folder as a TorchAdapter (eval mode)."""
    config = read_config(folder)
    learned = config["learned_adapters"]
    if hand not in learned:
        have = ", ".join(sorted(learned)) or "none"
        raise ExportError(f"{folder} has no learned adapter for {hand} (it has: {have})")
    adapter = TorchAdapter(learned[hand])
    adapter.load_flax(_tensors(folder, learned[hand]["file"]))
    return adapter.eval()
