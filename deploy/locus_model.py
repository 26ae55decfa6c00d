#!/usr/bin/python3
"""Reads a locus model file (docs/MODEL_FORMAT.md) and runs its networks with numpy.

A model file is a 24-byte header (magic LOCUSMDL, format version, CRC-32 and size of the
payload) and one `locus.model.ModelFile` message (common/proto/model.proto, which imports
common/proto/config.proto). This module checks the header, compiles the two .proto files with
protoc into a temporary directory, parses the payload and builds one network per `Network`
message: numpy arrays under the file's tensor names (`conv.conv1.weight`, `mlp.fc1.weight`,
`head.action.weight`, `encoder.fc2.bias`...) and a forward pass in float64. The names and shapes
are those of PyTorch's Conv2d and Linear, so `net.state_dict()` loads into an equivalent
torch.nn.Module as it is (`{k: torch.from_numpy(v) for k, v in net.state_dict().items()}`).

As a library:
    import locus_model
    model = locus_model.load("models/default/policy.pb")
    embedding = model.encoder(layout)          # layout [B, 1, h, w] (1 = obstacle)
    logits = model.actor(obs, embedding)       # obs [B, C, n, n]
    value = model.critic(critic_obs, embedding)

From the command line, the counterpart of `locus-eval model-forward` (same input and output):
    deploy/locus_model.py forward --model FILE --input OBS.json
    deploy/locus_model.py info --model FILE

Needs numpy and protobuf for Python (Debian's python3-numpy and python3-protobuf) and protoc
(protobuf-compiler). Finds the .proto files in the source tree (beside deploy/) or, installed,
in PREFIX/share/locus/proto (beside scripts/).
"""
import argparse
import importlib
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zlib

import numpy as np

MAGIC = b"LOCUSMDL"
FORMAT_VERSION = 1
HEADER = 24
_HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The source tree (deploy/locus_model.py) or an install (share/locus/scripts/locus_model.py).
PROTO_ROOTS = [_HERE, os.path.join(_HERE, "proto")]

_model_pb2 = None


def proto_root():
    for root in PROTO_ROOTS:
        if os.path.isfile(os.path.join(root, "common", "proto", "model.proto")):
            return root
    raise RuntimeError("common/proto/model.proto not found under " + " or ".join(PROTO_ROOTS))


def proto_module(root=None):
    """The generated model_pb2 of `root`'s common/proto/*.proto (compiled once per process)."""
    global _model_pb2
    if _model_pb2 is None:
        root = root or proto_root()
        out = tempfile.mkdtemp(prefix="locus_proto_")
        try:
            try:
                subprocess.run(["protoc", f"-I{root}", f"--python_out={out}",
                                "common/proto/config.proto", "common/proto/model.proto"],
                               check=True, capture_output=True, text=True)
            except FileNotFoundError:
                raise RuntimeError("protoc is not installed (Debian: protobuf-compiler)")
            except subprocess.CalledProcessError as e:
                raise RuntimeError(f"protoc failed on {root}/common/proto: {e.stderr.strip()}")
            sys.path.insert(0, out)
            try:
                _model_pb2 = importlib.import_module("common.proto.model_pb2")
            except ImportError as e:
                raise RuntimeError(f"protobuf for Python is missing (Debian: python3-protobuf): {e}")
            finally:
                sys.path.remove(out)
        finally:
            shutil.rmtree(out, ignore_errors=True)
    return _model_pb2


def read_model_file(path):
    """The ModelFile message of `path`, after checking magic, version, size and checksum."""
    with open(path, "rb") as f:
        data = f.read()
    if len(data) < HEADER or data[:8] != MAGIC:
        raise ValueError(f"{path}: not a locus model file (no LOCUSMDL header)")
    version, crc, size = struct.unpack("<IIQ", data[8:HEADER])
    if version != FORMAT_VERSION:
        raise ValueError(f"{path}: format version {version}, this reader knows {FORMAT_VERSION}")
    payload = data[HEADER:]
    if len(payload) != size:
        raise ValueError(f"{path}: truncated or padded: the header announces {size} payload "
                         f"bytes, the file holds {len(payload)}")
    if zlib.crc32(payload) & 0xFFFFFFFF != crc:
        raise ValueError(f"{path}: checksum mismatch (the payload is corrupt)")
    message = proto_module().ModelFile()
    message.ParseFromString(payload)
    return message


def relu(x):
    return np.maximum(x, 0.0)


def conv2d(x, weight, bias, stride, padding):
    """x [B, C, H, W], weight [O, C, k, k], bias [O] -> [B, O, H', W'] (zero padding, as
    torch.nn.Conv2d)."""
    if padding > 0:
        x = np.pad(x, ((0, 0), (0, 0), (padding, padding), (padding, padding)))
    k = weight.shape[2]
    windows = np.lib.stride_tricks.sliding_window_view(x, (k, k), axis=(2, 3))
    windows = windows[:, :, ::stride, ::stride]  # [B, C, H', W', k, k]
    out = np.tensordot(windows, weight, axes=([1, 4, 5], [1, 2, 3]))  # [B, H', W', O]
    return out.transpose(0, 3, 1, 2) + bias[None, :, None, None]


def max_pool2d(x, pool):
    """Non-overlapping pool x pool windows (the remainder rows and columns dropped)."""
    b, c, h, w = x.shape
    h, w = h // pool, w // pool
    return x[:, :, :h * pool, :w * pool].reshape(b, c, h, pool, w, pool).max(axis=(3, 5))


def linear(x, weight, bias):
    return x @ weight.T + bias


class Network:
    """A network's tensors (float64 numpy arrays by name) and their shapes' check."""

    def __init__(self, network, shapes):
        self.name = network.name
        self.params = {}
        for t in network.tensors:
            self.params[t.name] = np.asarray(t.data, dtype=np.float64).reshape(list(t.shape))
        if set(self.params) != set(shapes):
            raise ValueError(f"network '{self.name}': tensors "
                             f"{sorted(set(self.params) ^ set(shapes))} do not match its "
                             "architecture")
        for name, shape in shapes.items():
            if tuple(self.params[name].shape) != tuple(shape):
                raise ValueError(f"network '{self.name}': tensor {name} has shape "
                                 f"{list(self.params[name].shape)}, its architecture "
                                 f"{list(shape)}")

    def state_dict(self):
        """The tensors by name, as float32 arrays (torch's state_dict names and shapes)."""
        return {k: v.astype(np.float32) for k, v in self.params.items()}

    def _conv(self, prefix, x, i, c):
        return relu(conv2d(x, self.params[f"{prefix}.conv{i}.weight"],
                           self.params[f"{prefix}.conv{i}.bias"], c.stride, c.padding))

    def _linear(self, name, x):
        return linear(x, self.params[f"{name}.weight"], self.params[f"{name}.bias"])


class PolicyNet(Network):
    """[conv + ReLU]* -> max-pool -> flatten (c, y, x) -> concat(embedding) -> [FC + ReLU]* ->
    one linear layer per head."""

    def __init__(self, network):
        arch = network.policy_net
        self.arch = arch
        self.head_names = [h.name for h in arch.heads]
        shapes = {}
        channels, side = arch.in_channels, arch.window
        for i, c in enumerate(arch.conv, 1):
            shapes[f"conv.conv{i}.weight"] = (c.out_channels, channels, c.kernel, c.kernel)
            shapes[f"conv.conv{i}.bias"] = (c.out_channels,)
            channels = c.out_channels
            side = (side + 2 * c.padding - c.kernel) // c.stride + 1
        if arch.pool > 1:
            side //= arch.pool
        width = channels * side * side + arch.embedding_dim
        for i, h in enumerate(arch.hidden, 1):
            shapes[f"mlp.fc{i}.weight"] = (h, width)
            shapes[f"mlp.fc{i}.bias"] = (h,)
            width = h
        for h in arch.heads:
            shapes[f"head.{h.name}.weight"] = (h.outputs, width)
            shapes[f"head.{h.name}.bias"] = (h.outputs,)
        super().__init__(network, shapes)

    def obs_size(self):
        return self.arch.in_channels * self.arch.window * self.arch.window

    def trunk(self, obs, embedding=None):
        x = np.asarray(obs, dtype=np.float64).reshape(
            -1, self.arch.in_channels, self.arch.window, self.arch.window)
        for i, c in enumerate(self.arch.conv, 1):
            x = self._conv("conv", x, i, c)
        if self.arch.pool > 1:
            x = max_pool2d(x, self.arch.pool)
        x = x.reshape(x.shape[0], -1)
        if self.arch.embedding_dim > 0:
            e = np.asarray(embedding, dtype=np.float64).reshape(x.shape[0], -1)
            x = np.concatenate([x, e], axis=1)
        for i in range(1, len(self.arch.hidden) + 1):
            x = relu(self._linear(f"mlp.fc{i}", x))
        return x

    def __call__(self, obs, embedding=None, head=None):
        """The output [B, outputs] of `head` (default: the first, "action" or "value")."""
        return self._linear(f"head.{head or self.head_names[0]}", self.trunk(obs, embedding))


class LayoutEncoder(Network):
    """[conv + ReLU]* -> flatten (c, y, x) -> FC + ReLU -> FC (the linear embedding)."""

    def __init__(self, network):
        arch = network.layout_coder
        self.arch = arch
        shapes = {}
        channels, h, w = 1, arch.height, arch.width
        for i, c in enumerate(arch.encoder_conv, 1):
            shapes[f"encoder.conv{i}.weight"] = (c.out_channels, channels, c.kernel, c.kernel)
            shapes[f"encoder.conv{i}.bias"] = (c.out_channels,)
            channels = c.out_channels
            h = (h + 2 * c.padding - c.kernel) // c.stride + 1
            w = (w + 2 * c.padding - c.kernel) // c.stride + 1
        shapes["encoder.fc1.weight"] = (arch.encoder_hidden, channels * h * w)
        shapes["encoder.fc1.bias"] = (arch.encoder_hidden,)
        shapes["encoder.fc2.weight"] = (arch.embedding_dim, arch.encoder_hidden)
        shapes["encoder.fc2.bias"] = (arch.embedding_dim,)
        super().__init__(network, shapes)

    def in_size(self):
        return self.arch.height * self.arch.width

    def __call__(self, layout):
        """layout [B, 1, h, w] (1 = obstacle) -> embedding [B, embedding_dim]."""
        x = np.asarray(layout, dtype=np.float64).reshape(-1, 1, self.arch.height, self.arch.width)
        for i, c in enumerate(self.arch.encoder_conv, 1):
            x = self._conv("encoder", x, i, c)
        x = relu(self._linear("encoder.fc1", x.reshape(x.shape[0], -1)))
        return self._linear("encoder.fc2", x)


def build_network(network):
    """The network of one `Network` message, with its tensors (every tensor of the architecture
    and of the file, with the same shapes)."""
    kind = network.WhichOneof("arch")
    if kind == "policy_net":
        return PolicyNet(network)
    if kind == "layout_coder":
        if network.layout_coder.part != network.layout_coder.ENCODER:
            raise ValueError(f"network '{network.name}': only the layout encoder is supported")
        return LayoutEncoder(network)
    raise ValueError(f"network '{network.name}' has no architecture")


class Model:
    """The networks of a model file: actor, critic, estimator (a deployed model's separate
    estimate network), encoder (each None when absent), and the file's policy version and value
    normalisation (mean, std of the critic's targets)."""

    def __init__(self, path):
        self.file = read_model_file(path)
        nets = {n.name: n for n in self.file.networks}
        self.actor = build_network(nets["actor"]) if "actor" in nets else None
        self.critic = build_network(nets["critic"]) if "critic" in nets else None
        self.estimator = build_network(nets["estimator"]) if "estimator" in nets else None
        self.encoder = build_network(nets["layout_encoder"]) if "layout_encoder" in nets else None
        self.policy_version = self.file.policy_version
        vn = self.file.value_norm if self.file.HasField("value_norm") else (
            self.file.training.value_norm if self.file.training.HasField("value_norm") else None)
        self.value_norm = (vn.mean, vn.var ** 0.5) if vn is not None and vn.count > 0 else None


def load(path):
    return Model(path)


def _field(o, i, name, expected):
    """observations[i][name], flattened, with `expected` finite values."""
    try:
        v = np.asarray(o[name], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"observations[{i}].{name}: not an array of numbers")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"observations[{i}].{name}: not finite")
    if v.size != expected:
        raise ValueError(f"observations[{i}].{name} has {v.size} values, expected {expected}")
    return v


def forward(model, observations):
    """What `locus-eval model-forward` gives for `observations` (a list of dicts with "actor",
    "layout" or "embedding", optional "mask" and "critic")."""
    actor = model.actor
    if actor is None:
        raise ValueError("the model has no actor")
    actions = next(h.outputs for h in actor.arch.heads if h.name == "action")
    emb_dim = actor.arch.embedding_dim
    estimate_net = model.estimator or (actor if "estimate" in actor.head_names else None)
    out = []
    for i, o in enumerate(observations):
        if "actor" not in o:
            raise ValueError(f"observations[{i}]: missing \"actor\"")
        obs = _field(o, i, "actor", actor.obs_size())
        if np.any(obs < 0.0) or np.any(obs > 1.0):
            raise ValueError(f"observations[{i}].actor: values must be in [0, 1]")
        mask = np.ones(actions, dtype=bool)
        if "mask" in o:
            m = _field(o, i, "mask", actions)
            if np.any((m != 0.0) & (m != 1.0)):
                raise ValueError(f"observations[{i}].mask: entries must be 0 or 1")
            mask = m != 0.0
            if not mask.any():
                raise ValueError(f"observations[{i}].mask: no legal action")
        emb = np.zeros((1, emb_dim))
        if emb_dim > 0:
            if "embedding" in o:
                emb = _field(o, i, "embedding", emb_dim).reshape(1, -1)
            elif "layout" in o and model.encoder is not None:
                emb = model.encoder(_field(o, i, "layout", model.encoder.in_size()))
            else:
                raise ValueError(f"observations[{i}]: needs \"layout\" or \"embedding\"")
        logits = actor(obs, emb, "action")[0]
        if not np.all(np.isfinite(logits)):
            raise ValueError(f"observations[{i}]: the actor's logits are not finite for this input")
        masked = np.where(mask, logits, -np.inf)
        probs = np.exp(masked - masked.max())
        probs /= probs.sum()
        entry = {"logits": logits.tolist(), "probs": probs.tolist(),
                 "greedy_action": int(np.argmax(masked))}
        if emb_dim > 0:
            entry["embedding"] = emb[0].tolist()
        if estimate_net is not None:
            entry["estimate"] = estimate_net(obs, emb, "estimate")[0].tolist()
        if "critic" in o:
            if model.critic is None:
                raise ValueError(f"observations[{i}].critic given but the model has no critic")
            cobs = _field(o, i, "critic", model.critic.obs_size())
            entry["value"] = float(model.critic(cobs, emb, "value")[0, 0])
        out.append(entry)
    return {"policy_version": model.policy_version, "outputs": out}


def _forward(args):
    model = load(args.model)
    with open(args.input) as f:
        data = json.load(f)
    if not isinstance(data, dict) or not isinstance(data.get("observations"), list):
        raise ValueError("input: expected an object with an \"observations\" array")
    print(json.dumps(forward(model, data["observations"])))


def _info(args):
    model = load(args.model)
    print(json.dumps({
        "policy_version": model.policy_version,
        "networks": {n.name: {"arch": n.WhichOneof("arch"), "tensors": len(n.tensors),
                              "params": sum(len(t.data) for t in n.tensors)}
                     for n in model.file.networks},
        "value_norm": model.value_norm}, indent=2))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    f = sub.add_parser("forward", help="the counterpart of locus-eval model-forward")
    f.add_argument("--model", required=True)
    f.add_argument("--input", required=True)
    i = sub.add_parser("info", help="the networks of a model file")
    i.add_argument("--model", required=True)
    args = parser.parse_args()
    try:
        (_forward if args.command == "forward" else _info)(args)
    except (ValueError, RuntimeError, OSError, KeyError) as e:
        print(f"locus_model.py: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
