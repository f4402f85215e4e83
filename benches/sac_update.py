#!/usr/bin/env python3
"""A plain PyTorch-from-Python SAC update at the paper's sizes: the reference that
`benches/sac-vs-pytorch` times `agdrp`'s tch update against (docs/BENCHMARKS.md).

The same algorithm, sizes and batch as `src/agent/torch/sac.rs` under `AgentConfig::default()`
(paper Table I; Haarnoja et al. 2018 with the value network, as the AGDRP paper's §III-C):
actor [1024, 512] tanh-squashed Gaussian, twin critics [1024, 512, 256] used through their
minimum, value network [256, 256] with a soft-updated target (tau = 0.01), automatic entropy
tuning, Adam (lr 3e-4) for each network, gamma = 0.9, batch 32, per-vehicle encoding sizes
(obs 30, act 5). Written the way a PyTorch user writes it (CleanRL's sac_continuous_action.py
layout with the value network added): nn.Sequential, torch.optim.Adam, zero_grad / backward /
step, the batch copied into fresh tensors each update as agdrp copies its replay sample.

Prints one JSON line: {"updates_per_s": ..., "ms_per_update": ..., ...}.
"""

import argparse
import json
import math
import time
import warnings

# torch probes numpy at import; the bootstrap venv has none and needs none here.
warnings.filterwarnings("ignore", message="Failed to initialize NumPy")
import torch  # noqa: E402
from torch import nn  # noqa: E402

OBS, ACT = 30, 5
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


def mlp(sizes, relu_last=False):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i + 2 < len(sizes) or relu_last:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    def __init__(self):
        super().__init__()
        self.trunk = mlp([OBS, 1024, 512], relu_last=True)
        self.mean = nn.Linear(512, ACT)
        self.log_std = nn.Linear(512, ACT)

    def sample(self, obs):
        h = self.trunk(obs)
        mu = self.mean(h)
        log_std = self.log_std(h).clamp(LOG_STD_MIN, LOG_STD_MAX)
        std = log_std.exp()
        u = mu + std * torch.randn_like(mu)
        a = torch.tanh(u)
        normal = torch.distributions.Normal(mu, std)
        logp = (normal.log_prob(u) - torch.log(1 - a.pow(2) + 1e-6)).sum(-1)
        return a, logp


class Critic(nn.Module):
    def __init__(self):
        super().__init__()
        self.net = mlp([OBS + ACT, 1024, 512, 256, 1])

    def forward(self, obs, act):
        return self.net(torch.cat([obs, act], -1)).squeeze(-1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (default 1, as agdrp's --torch-threads)")
    ap.add_argument("--warmup", type=int, default=50, help="updates before timing")
    ap.add_argument("--updates", type=int, default=400, help="timed updates")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument(
        "--lean",
        action="store_true",
        help="a tuned variant: critics frozen (requires_grad off) for the actor's backward, as "
        "agdrp differentiates the actor loss for the actor's parameters only, and Adam(foreach=True)",
    )
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(1)

    actor, q1, q2 = Actor(), Critic(), Critic()
    value, value_target = mlp([OBS, 256, 256, 1]), mlp([OBS, 256, 256, 1])
    value_target.load_state_dict(value.state_dict())
    log_alpha = torch.tensor([math.log(0.2)], requires_grad=True)
    lr = 3e-4
    adam = {"lr": lr, "foreach": True} if args.lean else {"lr": lr}
    actor_opt = torch.optim.Adam(actor.parameters(), **adam)
    q_params = list(q1.parameters()) + list(q2.parameters())
    q_opt = torch.optim.Adam(q_params, **adam)
    v_opt = torch.optim.Adam(value.parameters(), **adam)
    a_opt = torch.optim.Adam([log_alpha], **adam)
    gamma, tau, target_entropy = 0.9, 0.01, -float(ACT)

    n = args.batch
    # One replay sample's worth of float32 data (uniform in [-1, 1], as the Rust bench's),
    # copied into fresh tensors every update.
    def u(*shape):
        return torch.rand(*shape) * 2 - 1

    sample = {
        "obs": u(n, OBS),
        "act": u(n, ACT),
        "rew": u(n),
        "next_obs": u(n, OBS),
        "done": torch.zeros(n),
    }

    def update():
        obs = sample["obs"].clone()
        act = sample["act"].clone()
        rew = sample["rew"].clone()
        next_obs = sample["next_obs"].clone()
        done = sample["done"].clone()
        alpha = log_alpha.exp().item()
        # 1. Critics on r + gamma (1 - done) V'(s').
        with torch.no_grad():
            y = rew + gamma * (1 - done) * value_target(next_obs).squeeze(-1)
        q_loss = 0.5 * ((q1(obs, act) - y).pow(2).mean() + (q2(obs, act) - y).pow(2).mean())
        q_opt.zero_grad()
        q_loss.backward()
        q_opt.step()
        # 2. Actor, value network and temperature from one reparameterised draw.
        a_new, logp = actor.sample(obs)
        if args.lean:
            for p in q_params:
                p.requires_grad_(False)
        q_new = torch.min(q1(obs, a_new), q2(obs, a_new))
        actor_loss = (alpha * logp - q_new).mean()
        actor_opt.zero_grad()
        actor_loss.backward()
        actor_opt.step()
        if args.lean:
            for p in q_params:
                p.requires_grad_(True)
        v_target = (q_new - alpha * logp).detach()
        v_loss = (value(obs).squeeze(-1) - v_target).pow(2).mean()
        v_opt.zero_grad()
        v_loss.backward()
        v_opt.step()
        a_loss = -(log_alpha * (logp.detach() + target_entropy)).mean()
        a_opt.zero_grad()
        a_loss.backward()
        a_opt.step()
        # 3. Soft update of the value target.
        with torch.no_grad():
            for t, p in zip(value_target.parameters(), value.parameters()):
                t.mul_(1 - tau).add_(p, alpha=tau)
        return q_loss.item()

    for _ in range(args.warmup):
        update()
    times = []
    for _ in range(args.updates):
        t0 = time.perf_counter()
        update()
        times.append(time.perf_counter() - t0)
    mean = sum(times) / len(times)
    print(
        json.dumps(
            {
                "impl": "pytorch-python-lean" if args.lean else "pytorch-python",
                "torch": torch.__version__,
                "threads": args.threads,
                "batch": n,
                "updates": args.updates,
                "ms_per_update": mean * 1e3,
                "ms_median": sorted(times)[len(times) // 2] * 1e3,
                "updates_per_s": 1.0 / mean,
            }
        )
    )


if __name__ == "__main__":
    main()
