#!/usr/bin/env python3
"""Check that a driftguard model directory is readable by PyTorch-side tools.

Loads actor.safetensors and critic.safetensors with the `safetensors` package
(numpy backend, so no torch install is needed; `safetensors.torch.load_file`
reads the same files), and checks every tensor named in model.json exists
with dtype float32, the stated shape and finite values, and that no extra
tensors are present. Runs a forward pass of both networks in numpy on a
zero state as a sanity check. Exit status 0 on success, 1 with one line per
problem otherwise.

Usage: check_model.py [MODEL_DIR]   (default: fixtures/model)
"""

import json
import sys
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file

ACTS = {
    "relu": lambda x: np.maximum(x, 0.0),
    "tanh": np.tanh,
    "identity": lambda x: x,
}


def check_net(path, layers, in_dim, problems):
    tensors = load_file(str(path))
    expected = set()
    x = np.zeros((1, in_dim), dtype=np.float32)
    for i, layer in enumerate(layers):
        out_dim, fan_in = layer["weight_shape"]
        for name, shape in ((layer["weight"], (out_dim, fan_in)), (layer["bias"], (out_dim,))):
            expected.add(name)
            t = tensors.get(name)
            if t is None:
                problems.append(f"{path}: tensor {name} missing")
                return None
            if t.dtype != np.float32 or tuple(t.shape) != shape:
                problems.append(f"{path}: tensor {name}: {t.dtype} {tuple(t.shape)}, expected float32 {shape}")
                return None
            if not np.all(np.isfinite(t)):
                problems.append(f"{path}: tensor {name} has non-finite values")
        if i == 0 and fan_in != in_dim:
            problems.append(f"{path}: first layer takes {fan_in} inputs, expected {in_dim}")
            return None
        w, b = tensors[layer["weight"]], tensors[layer["bias"]]
        x = ACTS[layer["activation"]](x @ w.T + b)  # nn.Linear: y = x W^T + b
    extra = set(tensors) - expected
    if extra:
        problems.append(f"{path}: unexpected tensors {sorted(extra)}")
    return x


def main():
    model_dir = Path(sys.argv[1] if len(sys.argv) > 1 else "fixtures/model")
    meta = json.loads((model_dir / "model.json").read_text())
    problems = []
    if meta.get("format_version") != 1:
        problems.append(f"{model_dir}/model.json: format_version {meta.get('format_version')}, expected 1")
    s, a, h = meta["state_dim"], meta["action_dim"], meta["hidden"]
    want_actor = [[h, s], [h, h], [a, h]]
    want_critic = [[h, s + a], [h, h], [1, h]]
    if [l["weight_shape"] for l in meta["actor_layers"]] != want_actor:
        problems.append(f"{model_dir}/model.json: actor shapes are not {want_actor}")
    if [l["weight_shape"] for l in meta["critic_layers"]] != want_critic:
        problems.append(f"{model_dir}/model.json: critic shapes are not {want_critic}")
    act = check_net(model_dir / "actor.safetensors", meta["actor_layers"], s, problems)
    q = check_net(model_dir / "critic.safetensors", meta["critic_layers"], s + a, problems)
    if act is not None and not np.all(np.abs(act) <= 1.0):
        problems.append("actor output outside [-1, 1]")
    for p in problems:
        print(p)
    if problems:
        return 1
    print(
        f"{model_dir}: actor {s}->{h}->{h}->{a}, critic {s + a}->{h}->{h}->1, float32, finite; "
        f"mu(0) = {np.round(act[0], 4).tolist()}, Q(0, 0) = {float(q[0, 0]):.4f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
