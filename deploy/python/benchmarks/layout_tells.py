#!/usr/bin/python3
"""Does the layout alone tell the scenario? Two layout-only classifiers, printed as JSON.

For a config, draws boards with ``locus.Env`` (episode i of seed S is ``locus-eval --seed S``'s
episode i) and classifies each board's scenario (reachable, unreachable, absent) from its
obstacle map alone:
- the pocket rule: "an enclosed free region means unreachable" (else: reachable);
- a small convolutional network trained on ``--train`` boards of one seed and tested on
  ``--test`` boards of another (PyTorch, CPU).
At chance a classifier scores the largest class's share (1/3 with equal scenario weights). With
today's generator an enclosure is drawn on unreachable boards only, so both score far above it;
with ``env.decoy_enclosures`` (``deploy/configs/decoys.textproto``) neither should.

Usage (Debian's python3-torch and libopenblas0-pthread; a release build):
  env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE PYTHONPATH=build/release/python \\
      /usr/bin/python3 deploy/python/benchmarks/layout_tells.py \\
      --config deploy/configs/default.textproto --config deploy/configs/decoys.textproto
"""

import argparse
import json
import os
import time
from collections import deque

import numpy as np
import torch
import torch.nn as nn

import locus

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(
    __file__)))))


def boards(config, seed, count):
    env = locus.Env(config, seed=seed)
    layouts, labels = [], []
    for _ in range(count):
        env.reset()
        layouts.append(env.obstacles.astype(np.float32))
        labels.append(locus.SCENARIOS.index(env.scenario))
    return np.stack(layouts), np.array(labels)


def enclosed(obstacle):
    """Whether the free cells form more than one 4-connected region (a diagonal step between two
    obstacles is not a move, so 4-connectivity is the env's reachability)."""
    h, w = obstacle.shape
    seen = np.zeros_like(obstacle, dtype=bool)
    regions = 0
    for y in range(h):
        for x in range(w):
            if obstacle[y, x] or seen[y, x]:
                continue
            regions += 1
            if regions > 1:
                return True
            queue = deque([(y, x)])
            seen[y, x] = True
            while queue:
                cy, cx = queue.popleft()
                for ny, nx in ((cy + 1, cx), (cy - 1, cx), (cy, cx + 1), (cy, cx - 1)):
                    if 0 <= ny < h and 0 <= nx < w and not obstacle[ny, nx] and not seen[ny, nx]:
                        seen[ny, nx] = True
                        queue.append((ny, nx))
    return False


def pocket_rule(layouts, labels):
    guess = np.array([1 if enclosed(l > 0.5) else 0 for l in layouts])
    pocket = guess == 1
    return {"accuracy": float((guess == labels).mean()),
            "boards_with_a_pocket_by_scenario": {
                s: float(pocket[labels == k].mean()) for k, s in enumerate(locus.SCENARIOS)
                if (labels == k).any()}}


def network(train_x, train_y, test_x, test_y, epochs, seed):
    torch.manual_seed(seed)
    h, w = train_x.shape[1:]
    net = nn.Sequential(
        nn.Conv2d(1, 16, 3, padding=1), nn.ReLU(),
        nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(),
        nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(), nn.Flatten(),
        nn.Linear(32 * ((h + 3) // 4) * ((w + 3) // 4), 64), nn.ReLU(), nn.Linear(64, 3))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    x = torch.from_numpy(train_x).unsqueeze(1)
    y = torch.from_numpy(train_y)
    start = time.time()
    for _ in range(epochs):
        perm = torch.randperm(len(x))
        for i in range(0, len(x), 256):
            idx = perm[i:i + 256]
            loss = nn.functional.cross_entropy(net(x[idx]), y[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        train_acc = (net(x).argmax(1) == y).float().mean().item()
        test_acc = (net(torch.from_numpy(test_x).unsqueeze(1)).argmax(1)
                    == torch.from_numpy(test_y)).float().mean().item()
    params = sum(p.numel() for p in net.parameters())
    return {"parameters": params, "epochs": epochs, "train_accuracy": train_acc,
            "test_accuracy": test_acc, "train_seconds": round(time.time() - start, 1)}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", action="append", required=True)
    p.add_argument("--train", type=int, default=50000)
    p.add_argument("--test", type=int, default=10000)
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    out = []
    for config in args.config:
        train_x, train_y = boards(config, 1, args.train)
        test_x, test_y = boards(config, 2, args.test)
        chance = float(np.bincount(test_y, minlength=3).max() / len(test_y))
        out.append({"config": os.path.relpath(os.path.abspath(config), ROOT),
                    "train_boards": args.train, "test_boards": args.test,
                    "train_seed": 1, "test_seed": 2, "chance": chance,
                    "pocket_rule": pocket_rule(test_x, test_y),
                    "network": network(train_x, train_y, test_x, test_y, args.epochs, 0)})
    print(json.dumps({"benchmark": "layout_tells", "results": out}, indent=2))


if __name__ == "__main__":
    main()
