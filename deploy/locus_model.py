#!/usr/bin/python3
"""Reads a locus model file (docs/MODEL_FORMAT.md) into PyTorch modules.

A model file is a 24-byte header (magic LOCUSMDL, format version, CRC-32 and size of the
payload) and one `locus.model.ModelFile` message (common/proto/model.proto, which imports
common/proto/config.proto; the import root is the repository root). This module checks the
header, compiles the two .proto files with protoc into a temporary directory, parses the
payload and builds one torch.nn.Module per network, with the file's tensors loaded under the
same names (`conv.conv1.weight`, `mlp.fc1.weight`, `head.action.weight`, `encoder.fc2.bias`...).

As a library:
    import locus_model
    model = locus_model.load("models/default/policy.pb")
    logits = model.actor(obs, model.encoder(layout))     # obs [B, C, n, n], layout [B, 1, h, w]

From the command line, the counterpart of `locus-eval model-forward` (same input and output):
    deploy/locus_model.py forward --model FILE --input OBS.json
    deploy/locus_model.py info --model FILE

Needs Debian's python3-torch and python3-protobuf, and protoc (protobuf-compiler).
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

import torch
import torch.nn as nn

MAGIC = b"LOCUSMDL"
FORMAT_VERSION = 1
HEADER = 24
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

_model_pb2 = None


def proto_module(root=REPO):
    """The generated model_pb2 of `root`'s common/proto/*.proto (compiled once per process)."""
    global _model_pb2
    if _model_pb2 is None:
        out = tempfile.mkdtemp(prefix="locus_proto_")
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
        finally:
            sys.path.remove(out)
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


class PolicyNet(nn.Module):
    """[conv + ReLU]* -> max-pool -> flatten (c, y, x) -> concat(embedding) -> [FC + ReLU]* ->
    one linear layer per head."""

    def __init__(self, arch):
        super().__init__()
        self.head_names = [h.name for h in arch.heads]
        self.conv = nn.ModuleDict()
        channels, side = arch.in_channels, arch.window
        for i, c in enumerate(arch.conv):
            self.conv[f"conv{i + 1}"] = nn.Conv2d(channels, c.out_channels, c.kernel,
                                                  stride=c.stride, padding=c.padding)
            channels = c.out_channels
            side = (side + 2 * c.padding - c.kernel) // c.stride + 1
        self.pool = nn.MaxPool2d(arch.pool) if arch.pool > 1 else nn.Identity()
        if arch.pool > 1:
            side //= arch.pool
        width = channels * side * side + arch.embedding_dim
        self.mlp = nn.ModuleDict()
        for i, h in enumerate(arch.hidden):
            self.mlp[f"fc{i + 1}"] = nn.Linear(width, h)
            width = h
        self.head = nn.ModuleDict({h.name: nn.Linear(width, h.outputs) for h in arch.heads})

    def trunk(self, obs, embedding):
        x = obs
        for conv in self.conv.values():
            x = torch.relu(conv(x))
        x = torch.flatten(self.pool(x), 1)
        if embedding is not None and embedding.shape[1] > 0:
            x = torch.cat([x, embedding], 1)
        for fc in self.mlp.values():
            x = torch.relu(fc(x))
        return x

    def forward(self, obs, embedding=None, head=None):
        """The output of `head` (default: the first, "action" or "value")."""
        return self.head[head or self.head_names[0]](self.trunk(obs, embedding))


class LayoutEncoder(nn.Module):
    """[conv + ReLU]* -> flatten (c, y, x) -> FC + ReLU -> FC (the linear embedding)."""

    def __init__(self, arch):
        super().__init__()
        self.encoder = nn.ModuleDict()
        channels, h, w = 1, arch.height, arch.width
        for i, c in enumerate(arch.encoder_conv):
            self.encoder[f"conv{i + 1}"] = nn.Conv2d(channels, c.out_channels, c.kernel,
                                                     stride=c.stride, padding=c.padding)
            channels = c.out_channels
            h = (h + 2 * c.padding - c.kernel) // c.stride + 1
            w = (w + 2 * c.padding - c.kernel) // c.stride + 1
        self.encoder["fc1"] = nn.Linear(channels * h * w, arch.encoder_hidden)
        self.encoder["fc2"] = nn.Linear(arch.encoder_hidden, arch.embedding_dim)
        self.convs = len(arch.encoder_conv)

    def forward(self, layout):
        """layout [B, 1, h, w] (1 = obstacle) -> embedding [B, embedding_dim]."""
        x = layout
        for i in range(self.convs):
            x = torch.relu(self.encoder[f"conv{i + 1}"](x))
        x = torch.relu(self.encoder["fc1"](torch.flatten(x, 1)))
        return self.encoder["fc2"](x)


def build_network(network):
    """A torch module for one `Network` message, with its tensors loaded (strict: every tensor
    of the module and of the file, with the same shapes)."""
    kind = network.WhichOneof("arch")
    if kind == "policy_net":
        module = PolicyNet(network.policy_net)
    elif kind == "layout_coder":
        if network.layout_coder.part != network.layout_coder.ENCODER:
            raise ValueError(f"network '{network.name}': only the layout encoder is supported")
        module = LayoutEncoder(network.layout_coder)
    else:
        raise ValueError(f"network '{network.name}' has no architecture")
    state = {}
    for t in network.tensors:
        state[t.name] = torch.tensor(list(t.data), dtype=torch.float32).reshape(list(t.shape))
    expected = set(module.state_dict().keys())
    if set(state) != expected:
        raise ValueError(f"network '{network.name}': tensors {sorted(set(state) ^ expected)} do "
                         "not match its architecture")
    module.load_state_dict(state, strict=True)
    return module.eval()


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


def _forward(args):
    model = load(args.model)
    if model.actor is None:
        raise ValueError(f"{args.model} has no actor")
    arch = next(n for n in model.file.networks if n.name == "actor").policy_net
    with open(args.input) as f:
        observations = json.load(f)["observations"]
    out = []
    with torch.no_grad():
        for i, o in enumerate(observations):
            obs = torch.tensor(o["actor"], dtype=torch.float32).reshape(
                1, arch.in_channels, arch.window, arch.window)
            if "embedding" in o:
                emb = torch.tensor(o["embedding"], dtype=torch.float32).reshape(1, -1)
            elif "layout" in o and model.encoder is not None:
                enc = next(n for n in model.file.networks if n.name == "layout_encoder")
                lay = torch.tensor(o["layout"], dtype=torch.float32).reshape(
                    1, 1, enc.layout_coder.height, enc.layout_coder.width)
                emb = model.encoder(lay)
            else:
                raise ValueError(f"observations[{i}]: needs \"layout\" or \"embedding\"")
            logits = model.actor(obs, emb, "action")[0]
            mask = torch.tensor(o.get("mask", [1] * logits.shape[0]), dtype=torch.bool)
            probs = torch.softmax(logits.masked_fill(~mask, float("-inf")), 0)
            entry = {"logits": logits.tolist(), "probs": probs.tolist(),
                     "greedy_action": int(torch.argmax(logits.masked_fill(~mask, float("-inf")))),
                     "embedding": emb[0].tolist()}
            if model.estimator is not None:
                entry["estimate"] = model.estimator(obs, emb, "estimate")[0].tolist()
            elif "estimate" in model.actor.head_names:
                entry["estimate"] = model.actor(obs, emb, "estimate")[0].tolist()
            if "critic" in o and model.critic is not None:
                carch = next(n for n in model.file.networks if n.name == "critic").policy_net
                cobs = torch.tensor(o["critic"], dtype=torch.float32).reshape(
                    1, carch.in_channels, carch.window, carch.window)
                entry["value"] = float(model.critic(cobs, emb, "value")[0, 0])
            out.append(entry)
    print(json.dumps({"policy_version": model.policy_version, "outputs": out}))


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
