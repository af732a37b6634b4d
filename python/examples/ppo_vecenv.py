"""Independent PPO (parameter sharing, CleanRL style) on swarmrl.VecEnv.

    pip install torch && python python/examples/ppo_vecenv.py [--updates 50]

A short, readable learner that shows the package is usable for learning, not a reproduction
of MAHPPO-AM (that is the Rust trainer). Each UAV's policy is one network shared by all UAVs
(its index one-hot in the input) over the global observation: per subcarrier a categorical
over K GUs + idle, sampled in (UAV, subcarrier) order with GUs already taken masked out
(eq. 33); power from softmax over N + 1 shares; speed, heading and polar angle from squashed
Gaussians. The critic values the global observation. Every PPO detail is in `update`.
"""

import argparse
import math
import time

import numpy as np
import torch
from torch import nn

import swarmrl

p = argparse.ArgumentParser()
p.add_argument("--envs", type=int, default=16)
p.add_argument("--steps", type=int, default=60, help="slots per env per update (T = 60)")
p.add_argument("--updates", type=int, default=50)
p.add_argument("--lr", type=float, default=3e-4)
p.add_argument("--gamma", type=float, default=0.95)
p.add_argument("--gae-lambda", type=float, default=0.95)
p.add_argument("--epochs", type=int, default=4)
p.add_argument("--minibatches", type=int, default=4)
p.add_argument("--clip", type=float, default=0.2)
p.add_argument("--entropy", type=float, default=0.01)
p.add_argument("--seed", type=int, default=0)
args = p.parse_args()
torch.manual_seed(args.seed)

envs = swarmrl.VecEnv(args.envs, seed=args.seed)
s = envs.scenario
E, M, K, N = args.envs, s["num_uavs"], s["num_users"], s["num_subcarriers"]
D = s["observation_len"]
P_MAX, V_MAX = s["p_max_w"], s["v_max_mps"]
CONT = (N + 1) + 3  # power share logits, speed, azimuth, polar


class Agent(nn.Module):
    def __init__(self):
        super().__init__()
        self.trunk = nn.Sequential(nn.Linear(D + M, 128), nn.Tanh(), nn.Linear(128, 128), nn.Tanh())
        self.assign = nn.Linear(128, N * (K + 1))
        self.mean = nn.Linear(128, CONT)
        self.log_std = nn.Parameter(torch.full((CONT,), -0.5))
        self.critic = nn.Sequential(nn.Linear(D, 128), nn.Tanh(), nn.Linear(128, 1))

    def heads(self, obs):  # obs [B, D] -> per UAV [B, M, ...]
        eye = torch.eye(M).expand(obs.shape[0], M, M)
        h = self.trunk(torch.cat([obs.unsqueeze(1).expand(-1, M, -1), eye], dim=2))
        return self.assign(h).view(-1, M, N, K + 1), self.mean(h)

    def act(self, obs, assignment=None, raw=None):
        """Samples (or scores the given) joint action; returns it, log-prob and entropy."""
        logits, mean = self.heads(obs)
        b = obs.shape[0]
        taken = torch.zeros(b, K + 1, dtype=torch.bool)
        chosen = torch.empty(b, M, N, dtype=torch.long) if assignment is None else assignment
        logp = torch.zeros(b)
        entropy = torch.zeros(b)
        for m in range(M):
            for n in range(N):
                dist = torch.distributions.Categorical(logits=logits[:, m, n].masked_fill(taken, -1e9))
                if assignment is None:
                    chosen[:, m, n] = dist.sample()
                c = chosen[:, m, n]
                logp += dist.log_prob(c)
                entropy += dist.entropy()
                taken = taken | (nn.functional.one_hot(c, K + 1).bool() & (c < K).unsqueeze(1))
        gauss = torch.distributions.Normal(mean, self.log_std.exp())
        raw = gauss.sample() if raw is None else raw
        logp += gauss.log_prob(raw).sum((1, 2))
        entropy += gauss.entropy().sum((1, 2))
        return chosen, raw, logp, entropy

    def value(self, obs):
        return self.critic(obs).squeeze(-1)


def to_env(chosen, raw):
    """The squashes: raw Gaussian samples -> physical units."""
    shares = torch.softmax(raw[..., : N + 1], dim=-1)[..., :N]
    return {
        "assignment": chosen.numpy(),
        "power_w": (P_MAX * shares).double().numpy(),
        "speed_mps": (V_MAX * torch.sigmoid(raw[..., N + 1])).double().numpy(),
        "azimuth_rad": torch.remainder(raw[..., N + 2] * math.pi, 2 * math.pi).double().numpy(),
        "polar_rad": (math.pi / 3 * (1 + torch.sigmoid(raw[..., N + 3]))).double().numpy(),
    }


agent = Agent()
opt = torch.optim.Adam(agent.parameters(), lr=args.lr, eps=1e-5)
obs_mean, obs_var, obs_count = np.zeros(D), np.ones(D), 1e-4


def normalise(o):
    global obs_mean, obs_var, obs_count
    batch_mean, batch_var, n = o.mean(0), o.var(0), o.shape[0]
    delta, total = batch_mean - obs_mean, obs_count + n
    obs_mean = obs_mean + delta * n / total
    obs_var = (obs_var * obs_count + batch_var * n + delta**2 * obs_count * n / total) / total
    obs_count = total
    return torch.as_tensor((o - obs_mean) / np.sqrt(obs_var + 1e-8), dtype=torch.float32)


def update(b_obs, b_assign, b_raw, b_logp, b_adv, b_ret):
    """The PPO update: clipped surrogate, value loss, entropy bonus, minibatch epochs."""
    size = b_obs.shape[0]
    for _ in range(args.epochs):
        for idx in torch.randperm(size).chunk(args.minibatches):
            _, _, logp, entropy = agent.act(b_obs[idx], b_assign[idx], b_raw[idx])
            ratio = (logp - b_logp[idx]).exp()
            adv = (b_adv[idx] - b_adv[idx].mean()) / (b_adv[idx].std() + 1e-8)
            pg = torch.max(-adv * ratio, -adv * ratio.clamp(1 - args.clip, 1 + args.clip)).mean()
            v = 0.5 * (agent.value(b_obs[idx]) - b_ret[idx]).pow(2).mean()
            loss = pg + v - args.entropy * entropy.mean()
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
            opt.step()


obs, _ = envs.reset(seed=args.seed)
start = time.time()
for u in range(1, args.updates + 1):
    rows = []
    o = normalise(np.array(obs))
    for _ in range(args.steps):
        with torch.no_grad():
            chosen, raw, logp, _ = agent.act(o)
            value = agent.value(o)
        obs, rew, term, trunc, infos = envs.step(to_env(chosen, raw))
        next_o = normalise(np.array(obs))
        # Truncation (the time limit): bootstrap from the final observation, not the reset one.
        boot = next_o.clone()
        if "final_obs" in infos:
            boot[infos["_final_obs"]] = normalise(np.array(infos["final_obs"]))[infos["_final_obs"]]
        with torch.no_grad():
            boot_v = agent.value(boot)
        rows.append((o, chosen, raw, logp, value, torch.as_tensor(np.array(rew), dtype=torch.float32),
                     torch.as_tensor(np.array(trunc)), boot_v))
        o = next_o
    # GAE over the rollout; an episode's end cuts the trace, its value bootstrapped above.
    adv = torch.zeros(E)
    advs = []
    for o_t, _, _, _, v_t, r_t, done_t, boot_t in reversed(rows):
        delta = r_t + args.gamma * boot_t - v_t
        adv = delta + args.gamma * args.gae_lambda * adv * (~done_t)
        advs.append(adv)
    advs.reverse()
    b = [torch.cat([r[i] for r in rows]) for i in range(5)]
    b_adv = torch.cat(advs)
    update(b[0], b[1], b[2], b[3], b_adv, b_adv + b[4])
    ret = torch.stack([r[5] for r in rows]).sum(0).mean().item()
    print(f"update {u:3d}  mean return per {args.steps} slots {ret:7.3f}  "
          f"({time.time() - start:5.1f} s)")
