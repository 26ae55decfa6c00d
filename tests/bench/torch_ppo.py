#!/usr/bin/python3
"""PyTorch reference for `locus-bench nn`'s ppo_minibatch512: the same step on the same shapes.

The SPEC networks (actor: conv 9->16, 16->32, 3x3 pad 1, ReLU, max-pool 2, flatten 288, concat
the 128-d embedding, FC 512, 256, 11; critic: the same trunk on 11 channels, FC 1), one PPO
minibatch of 512 samples: forward both, the clipped surrogate with a masked softmax, entropy and
value loss, backward both, gradient-norm clip 0.5 and an Adam step on each network. Prints JSON.

Usage (Debian's python3-torch; unset the OpenBLAS overrides of this machine's environment, or
OpenBLAS runs its generic kernels):
  env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE /usr/bin/python3 tests/bench/torch_ppo.py \
      --threads 1 2 --seconds 2
"""
import argparse
import json
import time

import torch
import torch.nn as nn

ACTIONS = 11


class PolicyNet(nn.Module):
    def __init__(self, channels, outputs, window=7, embedding=128):
        super().__init__()
        self.trunk = nn.Sequential(
            nn.Conv2d(channels, 16, 3, padding=1), nn.ReLU(),
            nn.Conv2d(16, 32, 3, padding=1), nn.ReLU(),
            nn.MaxPool2d(2), nn.Flatten())
        flat = 32 * (window // 2) ** 2
        self.head = nn.Sequential(
            nn.Linear(flat + embedding, 512), nn.ReLU(),
            nn.Linear(512, 256), nn.ReLU(),
            nn.Linear(256, outputs))

    def forward(self, obs, emb):
        return self.head(torch.cat([self.trunk(obs), emb], dim=1))


def bench(threads, seconds, batch=512):
    torch.set_num_threads(threads)
    torch.manual_seed(3)
    actor, critic = PolicyNet(9, ACTIONS), PolicyNet(11, 1)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=3e-4, eps=1e-5)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=3e-4, eps=1e-5)
    actor_obs = torch.rand(batch, 9, 7, 7)
    critic_obs = torch.rand(batch, 11, 7, 7)
    emb = torch.randn(batch, 128)
    masks = torch.rand(batch, ACTIONS) > 0.2
    masks[:, 8] = True  # idle is always legal
    actions = torch.multinomial(masks.float(), 1).squeeze(1)
    old_logp = torch.full((batch,), -2.4)
    adv = torch.randn(batch)
    returns = torch.randn(batch)

    def step():
        logits = actor(actor_obs, emb).masked_fill(~masks, -1e9)
        logp_all = torch.log_softmax(logits, dim=1)
        logp = logp_all.gather(1, actions[:, None]).squeeze(1)
        ratio = torch.exp(logp - old_logp)
        surrogate = torch.min(ratio * adv, torch.clamp(ratio, 0.8, 1.2) * adv)
        entropy = -(logp_all.exp() * logp_all).masked_fill(~masks, 0.0).sum(1)
        actor_loss = -(surrogate.mean() + 0.01 * entropy.mean())
        value_loss = 0.5 * ((critic(critic_obs, emb).squeeze(1) - returns) ** 2).mean()
        actor_opt.zero_grad()
        critic_opt.zero_grad()
        actor_loss.backward()
        value_loss.backward()
        nn.utils.clip_grad_norm_(actor.parameters(), 0.5)
        nn.utils.clip_grad_norm_(critic.parameters(), 0.5)
        actor_opt.step()
        critic_opt.step()

    for _ in range(10):
        step()
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        step()
        calls += 1
    elapsed = time.perf_counter() - start
    return {"threads": threads, "ppo_minibatch512": {"samples_per_sec": calls * batch / elapsed}}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seconds", type=float, default=2.0)
    args = parser.parse_args()
    print(json.dumps({"bench": "torch_ppo", "torch": torch.__version__,
                      "config": torch.__config__.parallel_info().splitlines()[0],
                      "results": [bench(t, args.seconds) for t in args.threads]}, indent=2))


if __name__ == "__main__":
    main()
