#!/usr/bin/python3
"""Speed of the Python module against the C++ env, printed as JSON.

Env steps per second of ``locus.VectorEnv`` stepped from Python on one thread, at each
``--num-envs``, with uniformly random legal actions drawn by numpy each step (as
``locus-bench env`` draws them in C++), and the C++ ``VectorEnv`` figure of ``locus-bench env``
at the same sizes in the same run; then the decisions per second of ``locus.Policy`` (greedy, the
shipped team's model) on batches of 1 and 256 envs.

Usage (from the repository, after a release build):
  PYTHONPATH=build/release/python /usr/bin/python3 deploy/python/benchmarks/env_speed.py \\
      --bench build/release/tests/bench/locus-bench [--config F] [--seconds 3]
"""

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

import locus

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(HERE)))


def random_legal(rng, mask):
    return (rng.random(mask.shape, dtype=np.float32) * mask).argmax(axis=-1).astype(np.int32)


def python_env_steps(config, num_envs, seconds, critic):
    env = locus.VectorEnv(config, num_envs, seed=1, critic=critic)
    _, info = env.reset()
    rng = np.random.default_rng(11)
    for _ in range(max(1, 20000 // num_envs)):  # warm-up, as locus-bench env
        _, _, _, _, info = env.step(random_legal(rng, info["action_mask"]))
    iterations, start = 0, time.perf_counter()
    chunk = max(1, 10000 // num_envs)
    while time.perf_counter() - start < seconds:
        for _ in range(chunk):
            _, _, _, _, info = env.step(random_legal(rng, info["action_mask"]))
        iterations += chunk
    elapsed = time.perf_counter() - start
    return {"num_envs": num_envs, "env_steps": iterations * num_envs, "seconds": elapsed,
            "env_steps_per_sec": iterations * num_envs / elapsed}


def policy_decisions(model, config, batch, seconds):
    policy = locus.Policy(model, config=config)
    env = locus.VectorEnv(policy.env_config, batch, seed=1, critic=False)
    obs, info = env.reset()
    emb = policy.embed(info["layout"])
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        policy.act(obs, info["action_mask"], embedding=emb)
        calls += 1
    elapsed = time.perf_counter() - start
    return {"batch_envs": batch, "agents": env.num_agents, "calls": calls, "seconds": elapsed,
            "team_decisions_per_sec": calls * batch / elapsed,
            "agent_decisions_per_sec": calls * batch * env.num_agents / elapsed}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--bench", default=os.path.join(ROOT, "build/release/tests/bench/locus-bench"))
    p.add_argument("--config", default=os.path.join(ROOT, "deploy/configs/default.textproto"),
                   help="a config file, or 'spec' for the SPEC defaults (locus-bench env's own)")
    p.add_argument("--model", default=os.path.join(ROOT, "models/default/policy.pb"))
    p.add_argument("--num-envs", type=int, nargs="+", default=[1, 64, 256])
    p.add_argument("--seconds", type=float, default=3.0)
    args = p.parse_args()

    spec = args.config == "spec"
    config = "" if spec else args.config  # empty text: every field at its default
    cpp = subprocess.run([args.bench, "env", "--json", *([] if spec else ["--config", config]),
                          "--seconds", str(args.seconds), "--num-envs", *map(str, args.num_envs)],
                         capture_output=True, text=True, check=True)
    cpp = json.loads(cpp.stdout)
    cpp_rows = cpp.get("vector_envs", [cpp["vector_env"]])
    rows = []
    for num_envs, c in zip(args.num_envs, cpp_rows):
        row = {"num_envs": num_envs, "cpp_env_steps_per_sec": c["env_steps_per_sec"]}
        for critic in (True, False):
            py = python_env_steps(config, num_envs, args.seconds, critic)
            key = "python" if critic else "python_no_critic"
            row[f"{key}_env_steps_per_sec"] = py["env_steps_per_sec"]
            row[f"{key}_vs_cpp"] = py["env_steps_per_sec"] / c["env_steps_per_sec"]
        rows.append(row)
    out = {
        "benchmark": "python_env",
        "what": "env steps/s of locus.VectorEnv stepped from Python on one thread (random legal "
                "actions drawn by numpy; observations, critic observations, masks and layouts "
                "copied into new arrays each step; python_no_critic: critic=False) against "
                "locus-bench env's C++ VectorEnv at the same num_envs, in the same run",
        "config": "SPEC defaults" if spec else os.path.relpath(args.config, ROOT),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "cpu": next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo")
                     if l.startswith("model name")), "unknown"),
        "env": rows,
        "policy": [policy_decisions(args.model, None if spec else config, b, args.seconds)
                   for b in (1, 256)],
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
