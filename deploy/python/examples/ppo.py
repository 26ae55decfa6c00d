#!/usr/bin/python3
"""PPO in PyTorch on locus's env through ``locus.VectorEnv``: one file, CleanRL-style.

Parameter sharing (one actor for every agent, on its own observation) and a centralized critic
(each agent's critic observation, with the source channels only a critic sees, gives the team's
value): MAPPO's recipe. Illegal actions are masked out of the softmax; a time-out is bootstrapped
from the final critic observation the VectorEnv keeps. Values are learned on returns scaled by
a running standard deviation. At the end (or every --eval-every updates) the greedy policy plays
the boards of ``locus-eval --config CONFIG --seed EVAL_SEED``, so its success per scenario reads
straight against ``locus-eval --policy uniform`` on the same boards.

Usage (Debian's python3-torch, after a release build; unset the OpenBLAS overrides):
  env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE PYTHONPATH=build/release/python \\
      /usr/bin/python3 deploy/python/examples/ppo.py --minutes 15 --threads 2
"""

import argparse
import json
import os
import time

import numpy as np
import torch
import torch.nn as nn

import locus

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(
    __file__)))))


def layer(module, gain=np.sqrt(2)):
    nn.init.orthogonal_(module.weight, gain)
    nn.init.zeros_(module.bias)
    return module


class Net(nn.Module):
    """conv 3x3 (16, 16) -> FC 128 -> head, on one agent's [C, n, n] window (about the quick
    config's own networks: conv 8 and 16, FC 128 and 64)."""

    def __init__(self, channels, window, outputs, head_gain):
        super().__init__()
        self.body = nn.Sequential(
            layer(nn.Conv2d(channels, 16, 3, padding=1)), nn.ReLU(),
            layer(nn.Conv2d(16, 16, 3, padding=1)), nn.ReLU(), nn.Flatten(),
            layer(nn.Linear(16 * window * window, 128)), nn.ReLU(),
            layer(nn.Linear(128, outputs), head_gain))

    def forward(self, x):
        return self.body(x)


def masked_logits(logits, mask):
    return torch.where(mask, logits, torch.full_like(logits, -1e9))


class RunningStd:
    """The running standard deviation of the discounted return, for scaling rewards."""

    def __init__(self, shape, gamma):
        self.ret = np.zeros(shape)
        self.gamma, self.count, self.mean, self.var = gamma, 1e-4, 0.0, 1.0

    def update(self, rewards, done):
        self.ret = self.ret * self.gamma + rewards
        x = self.ret.ravel()
        m, v, n = x.mean(), x.var(), x.size
        total = self.count + n
        delta = m - self.mean
        self.mean += delta * n / total
        self.var = (self.var * self.count + v * n + delta ** 2 * self.count * n / total) / total
        self.count = total
        self.ret[done] = 0.0
        return np.sqrt(self.var) + 1e-8


@torch.no_grad()
def evaluate(actor, config, seed, episodes):
    """Greedy play of locus-eval's boards (episode i: derive_seed(seed, [i])), per scenario."""
    env = locus.Env(config, seed=seed)
    out = {s: [0, 0, 0.0, 0.0] for s in locus.SCENARIOS}  # episodes, successes, length, cost
    for _ in range(episodes):
        obs, info = env.reset()
        scenario = env.scenario
        while True:
            logits = actor(torch.from_numpy(obs))
            action = masked_logits(logits, torch.from_numpy(info["action_mask"])).argmax(-1)
            obs, _, term, trunc, info = env.step(action.numpy().astype(np.int32))
            if term or trunc:
                ep = info["episode"]
                row = out[scenario]
                row[0] += 1
                row[1] += int(ep["success"][0])
                row[2] += float(ep["length"][0])
                row[3] += float(ep["cost"][0])
                break
    return {s: {"episodes": r[0], "success": r[1] / max(r[0], 1),
                "mean_length": r[2] / max(r[0], 1), "mean_cost": r[3] / max(r[0], 1)}
            for s, r in out.items() if r[0]}


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default=os.path.join(ROOT, "deploy/configs/quick.textproto"))
    p.add_argument("--minutes", type=float, default=15.0, help="training wall-time budget")
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=64, help="steps per env per update")
    p.add_argument("--epochs", type=int, default=4)
    p.add_argument("--minibatches", type=int, default=4)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--gae-lambda", type=float, default=0.95)
    p.add_argument("--clip", type=float, default=0.2)
    p.add_argument("--ent-coef", type=float, default=0.01)
    p.add_argument("--vf-coef", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--eval-seed", type=int, default=7)
    p.add_argument("--eval-episodes", type=int, default=1000)
    p.add_argument("--eval-every", type=int, default=0, help="updates between evaluations (0: end)")
    p.add_argument("--log", default="", help="write one JSON line per update here")
    args = p.parse_args()

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    env = locus.VectorEnv(args.config, args.num_envs, seed=args.seed)
    E, N, T, A = env.num_envs, env.num_agents, args.steps, locus.NUM_ACTIONS
    C, n, _ = env.obs_shape
    Cc = env.critic_obs_shape[0]
    actor = Net(C, n, A, 0.01)
    critic = Net(N * Cc, n, 1, 1.0)  # the team's critic observations, stacked
    opt = torch.optim.Adam(list(actor.parameters()) + list(critic.parameters()), lr=args.lr,
                           eps=1e-5)
    scaler = RunningStd(E, args.gamma)

    obs_buf = torch.zeros(T, E, N, C, n, n)
    cobs_buf = torch.zeros(T, E, N * Cc, n, n)
    mask_buf = torch.zeros(T, E, N, A, dtype=torch.bool)
    act_buf = torch.zeros(T, E, N, dtype=torch.long)
    logp_buf = torch.zeros(T, E, N)
    rew_buf = torch.zeros(T, E)
    done_buf = torch.zeros(T, E)   # the episode ended at this step (terminal or time-out)
    boot_buf = torch.zeros(T, E)   # value of the final state of a time-out (0 otherwise)
    val_buf = torch.zeros(T, E)

    obs, info = env.reset()
    start, env_steps, update, log = time.time(), 0, 0, None
    if args.log:
        log = open(args.log, "w")
    recent = {s: [] for s in range(3)}
    while time.time() - start < args.minutes * 60:
        update += 1
        for t in range(T):
            o = torch.from_numpy(obs)
            co = torch.from_numpy(info["critic_obs"]).reshape(E, N * Cc, n, n)
            m = torch.from_numpy(info["action_mask"])
            with torch.no_grad():
                logits = masked_logits(actor(o.reshape(E * N, C, n, n)), m.reshape(E * N, A))
                dist = torch.distributions.Categorical(logits=logits)
                a = dist.sample()
                val_buf[t] = critic(co).squeeze(-1)
            obs_buf[t], cobs_buf[t], mask_buf[t] = o, co, m
            act_buf[t] = a.reshape(E, N)
            logp_buf[t] = dist.log_prob(a).reshape(E, N)
            obs, rew, term, trunc, info = env.step(a.reshape(E, N).numpy().astype(np.int32))
            done = term | trunc
            std = scaler.update(rew.astype(np.float64), done)
            rew_buf[t] = torch.from_numpy(rew / std).float()
            done_buf[t] = torch.from_numpy(done.astype(np.float32))
            boot_buf[t] = 0.0
            if trunc.any():
                ended = np.flatnonzero(done)
                final = torch.from_numpy(info["final_critic_obs"]).reshape(-1, N * Cc, n, n)
                with torch.no_grad():
                    v = critic(final).squeeze(-1)
                for k, e in enumerate(ended):
                    if trunc[e]:
                        boot_buf[t, e] = v[k]
            ep = info["episode"]
            for s, ok in zip(ep["scenario"], ep["success"]):
                recent[int(s)] = (recent[int(s)] + [bool(ok)])[-200:]
            env_steps += E
        with torch.no_grad():
            next_v = critic(torch.from_numpy(info["critic_obs"]).reshape(E, N * Cc, n, n))
            next_v = next_v.squeeze(-1)
        adv = torch.zeros(T, E)
        last = torch.zeros(E)
        for t in reversed(range(T)):
            nv = next_v if t == T - 1 else val_buf[t + 1]
            nv = nv * (1.0 - done_buf[t]) + boot_buf[t]
            delta = rew_buf[t] + args.gamma * nv - val_buf[t]
            last = delta + args.gamma * args.gae_lambda * (1.0 - done_buf[t]) * last
            adv[t] = last
        ret = adv + val_buf

        b_obs = obs_buf.reshape(T * E, N, C, n, n)
        b_cobs = cobs_buf.reshape(T * E, N * Cc, n, n)
        b_mask, b_act, b_logp = (x.reshape(T * E, N, *x.shape[3:]) for x in
                                 (mask_buf, act_buf, logp_buf))
        b_adv, b_ret = adv.reshape(-1), ret.reshape(-1)
        size = T * E // args.minibatches
        stats = []
        for _ in range(args.epochs):
            perm = torch.randperm(T * E)
            for i in range(args.minibatches):
                idx = perm[i * size:(i + 1) * size]
                logits = masked_logits(actor(b_obs[idx].reshape(-1, C, n, n)),
                                       b_mask[idx].reshape(-1, A))
                dist = torch.distributions.Categorical(logits=logits)
                logp = dist.log_prob(b_act[idx].reshape(-1)).reshape(-1, N)
                ratio = (logp - b_logp[idx]).exp()
                mb_adv = b_adv[idx]
                mb_adv = ((mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)).unsqueeze(-1)
                pg = -torch.min(ratio * mb_adv,
                                ratio.clamp(1 - args.clip, 1 + args.clip) * mb_adv).mean()
                v = critic(b_cobs[idx]).squeeze(-1)
                vf = 0.5 * ((v - b_ret[idx]) ** 2).mean()
                ent = dist.entropy().mean()
                loss = pg + args.vf_coef * vf - args.ent_coef * ent
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(list(actor.parameters()) + list(critic.parameters()),
                                         0.5)
                opt.step()
                with torch.no_grad():
                    kl = ((ratio - 1) - (logp - b_logp[idx])).mean().item()
                stats.append((pg.item(), vf.item(), ent.item(), kl))
        row = {"update": update, "env_steps": env_steps,
               "wall_s": round(time.time() - start, 1),
               "env_steps_per_s": round(env_steps / (time.time() - start)),
               "sampled_success": {locus.SCENARIOS[s]: round(float(np.mean(v)), 3)
                                   for s, v in recent.items() if v},
               "entropy": round(float(np.mean([s[2] for s in stats])), 3),
               "approx_kl": round(float(np.mean([s[3] for s in stats])), 4)}
        if args.eval_every and update % args.eval_every == 0:
            row["greedy"] = evaluate(actor, args.config, args.eval_seed, 200)
        print(json.dumps(row), flush=True)
        if log:
            log.write(json.dumps(row) + "\n")
            log.flush()
    result = {"env_steps": env_steps, "updates": update,
              "train_wall_s": round(time.time() - start, 1), "threads": args.threads,
              "config": os.path.relpath(args.config, ROOT), "eval_seed": args.eval_seed,
              "greedy": evaluate(actor, args.config, args.eval_seed, args.eval_episodes)}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
