"""TorchRL's multi-agent PPO — MAPPO or IPPO — on swarmrl's PettingZoo env.

    python python/examples/torchrl_mappo.py [--algo mappo|ippo] [--minutes 10] [--iterations N]

Written the way TorchRL's multi-agent PPO tutorial is ("Multi-Agent Reinforcement Learning
(PPO) with TorchRL"), with nothing of swarmrl's own trainer: the env goes through TorchRL's
``PettingZooWrapper`` (one group ``"uav"`` of M agents), a ``MultiAgentMLP`` policy with shared
parameters, a ``MultiAgentMLP`` critic (centralised for MAPPO, per agent for IPPO), a
``Collector`` of one env, GAE and ``ClipPPOLoss``; the defaults are the tutorial's (6000
frames per batch, 30 epochs of minibatches of 400, learning rate 3e-4, 2 × 256 cells, gradient
norm 1, clip 0.2) but for γ = λ = 0.95, the ones the paper's MDP and swarmrl's runs use.

The hybrid action is one ``CompositeDistribution`` per agent:

* ``assignment``: per subcarrier a ``MaskedCategorical`` over the K GUs and idle, masked by the
  env's ``assignment_mask`` (``infos="flat"``). The agents sample independently, as MAPPO and
  IPPO do; a GU that two (UAV, subcarrier) pairs chose is left to the first in index order
  and the others idle (the env's default ``invalid_actions="repair"``, eq. 33), counted in the
  info's ``repairs_assignments_idled``.
* ``power_w``, ``speed_mps``, ``azimuth_rad``, ``polar_rad``: ``TanhNormal``s squashed into
  their boxes; a power vector over p_max is scaled onto it by the env (``repairs_power_scaled``).

The PPO loss sums each agent's log-probabilities over the components (TorchRL's default for
composite distributions); there is no entropy bonus (TanhNormal has no closed-form entropy
and a categorical cannot be reparametrised for TorchRL's sampled estimate). Progress — the
mean episode return of each batch, against wall time — is printed and, with ``--log FILE``,
written as CSV. ``--save FILE`` keeps the trained policy's state dict.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time

import torch
from tensordict.nn import CompositeDistribution, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data.replay_buffers import ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.data.replay_buffers.storages import LazyTensorStorage
from tensordict import TensorDict
from torchrl.envs import (
    DoubleToFloat,
    ExplorationType,
    PettingZooWrapper,
    RewardSum,
    TransformedEnv,
    set_exploration_type,
)
from torchrl.modules import MaskedCategorical, MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import swarmrl

CONTINUOUS = ("power_w", "speed_mps", "azimuth_rad", "polar_rad")
# The distribution writes its samples (and each one's log-probability beside it) under
# ("uav", "sample"); the policy then copies the samples into ("uav", "action"), which the env
# reads whole (a log-probability inside it would be taken for an action key).
SAMPLE = [("uav", "sample", k) for k in ("assignment",) + CONTINUOUS]
ACTION = [("uav", "action", k) for k in ("assignment",) + CONTINUOUS]


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--algo", choices=("mappo", "ippo"), default="mappo",
                   help="mappo: the critic sees every agent's input; ippo: each its own")
    p.add_argument("--config", default=None,
                   help="a TOML file of [env] fields (default: the paper's scenario)")
    p.add_argument("--minutes", type=float, default=10.0,
                   help="wall-clock budget of the training, evaluations during it not counted"
                        " (stops after the iteration that passes it)")
    p.add_argument("--iterations", type=int, default=None,
                   help="at most this many collect-and-train iterations (default: until --minutes)")
    p.add_argument("--frames-per-batch", type=int, default=6000,
                   help="env steps collected per iteration (T = 60: 100 episodes)")
    p.add_argument("--epochs", type=int, default=30, help="passes over each batch")
    p.add_argument("--minibatch-size", type=int, default=400)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--max-grad-norm", type=float, default=1.0)
    p.add_argument("--clip-epsilon", type=float, default=0.2)
    p.add_argument("--gamma", type=float, default=0.95)
    p.add_argument("--lmbda", type=float, default=0.95)
    p.add_argument("--hidden", type=int, default=256, help="cells per layer (2 layers)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1,
                   help="torch's intra-op threads (the collector's one-step forward passes of"
                        " small networks are slower when split across threads)")
    p.add_argument("--log", default=None, help="CSV of iteration, wall_s, frames, mean return")
    p.add_argument("--save", default=None, help="write the policy's state dict here")
    p.add_argument("--eval-every", type=int, default=0,
                   help="evaluate the policy's mode every N iterations during training, on"
                        " --eval-during-episodes episodes of seed --eval-during-seed (the"
                        " learner's run.eval_every_updates); its time is not training time")
    p.add_argument("--eval-during-episodes", type=int, default=64)
    p.add_argument("--eval-during-seed", type=int, default=1)
    p.add_argument("--eval-episodes", type=int, default=0,
                   help="then evaluate the trained policy (its mode) for this many episodes"
                        " through swarmrl.evaluate: the episodes `eval --seed` plays")
    p.add_argument("--eval-seed", type=int, default=0)
    p.add_argument("--eval-out", default=None, help="write the evaluation's summary as JSON")
    args = p.parse_args(argv)
    for name in ("eval_episodes", "eval_every"):
        if getattr(args, name) < 0:
            p.error(f"--{name.replace('_', '-')} must be 0 or more")
    if args.eval_during_episodes <= 0:
        p.error("--eval-during-episodes must be positive")
    for name in ("frames_per_batch", "minibatch_size", "hidden", "threads"):
        if getattr(args, name) <= 0:
            p.error(f"--{name.replace('_', '-')} must be positive")
    if args.epochs < 0:
        p.error("--epochs must be 0 or more")
    if args.frames_per_batch % args.minibatch_size:
        p.error("--frames-per-batch must be a multiple of --minibatch-size")
    if args.minutes <= 0 and args.iterations is None:
        p.error("--minutes must be positive (or give --iterations)")
    return args


def make_env(config, seed: int) -> TransformedEnv:
    base = PettingZooWrapper(
        env=swarmrl.parallel_env(config, infos="flat"),
        return_state=False,
        use_mask=False,  # no agent leaves an episode early
        seed=seed,
    )
    group = "uav"
    # float64 observations and continuous actions in the env, float32 in the networks.
    env = TransformedEnv(
        base,
        DoubleToFloat(
            in_keys=[(group, "observation")],
            in_keys_inv=[(group, "action", k) for k in CONTINUOUS],
        ),
    )
    env.append_transform(RewardSum(in_keys=[env.reward_key], out_keys=[(group, "episode_reward")]))
    return env


class Heads(nn.Module):
    """The shared per-agent network's output cut into each distribution's parameters."""

    def __init__(self, net: nn.Module, n: int, k: int):
        super().__init__()
        self.net, self.n, self.k = net, n, k

    def forward(self, obs, mask):
        n, k = self.n, self.k
        out = self.net(obs)
        logits = out[..., : n * (k + 1)].unflatten(-1, (n, k + 1))
        loc, raw_scale = out[..., n * (k + 1):].chunk(2, dim=-1)
        scale = nn.functional.softplus(raw_scale - 0.5) + 1e-3
        # (N powers, then speed, azimuth, polar: one each)
        cut = [(0, n), (n, n + 1), (n + 1, n + 2), (n + 2, n + 3)]
        cont = [t for a, b in cut for t in (loc[..., a:b], scale[..., a:b])]
        return (logits, mask > 0.5, *cont)


def make_actor(env: TransformedEnv, hidden: int) -> ProbabilisticActor:
    s = env.base_env._env.scenario
    m, k, n = s["num_uavs"], s["num_users"], s["num_subcarriers"]
    obs_dim = env.observation_spec["uav", "observation"].shape[-1]
    # Per agent: N×(K+1) assignment logits, then loc and scale of N powers and 3 motion values.
    n_cont = n + 3
    net = MultiAgentMLP(
        n_agent_inputs=obs_dim,
        n_agent_outputs=n * (k + 1) + 2 * n_cont,
        n_agents=m,
        centralised=False,
        share_params=True,
        depth=2,
        num_cells=hidden,
        activation_class=nn.Tanh,
    )

    heads = Heads(net, n, k)
    params = [("uav", "params", "assignment", "logits"), ("uav", "params", "assignment", "mask")]
    for key in CONTINUOUS:
        params += [("uav", "params", key, "loc"), ("uav", "params", key, "scale")]
    module = TensorDictModule(
        heads, in_keys=[("uav", "observation"), ("uav", "info", "assignment_mask")],
        out_keys=params,
    )
    # Each box's bounds, from the env's own action space.
    box = {
        "power_w": (0.0, s["p_max_w"]),
        "speed_mps": (0.0, s["v_max_mps"]),
        "azimuth_rad": (0.0, 2.0 * math.pi),
        "polar_rad": (math.pi / 3.0, 2.0 * math.pi / 3.0),
    }
    # Keys relative to the params TensorDict ("uav", "params"); samples go to ("uav", "action").
    distribution_map = {"assignment": MaskedCategorical}
    name_map = {"assignment": ("uav", "sample", "assignment")}
    extra_kwargs = {}
    for key in CONTINUOUS:
        distribution_map[key] = TanhNormal
        name_map[key] = ("uav", "sample", key)
        low, high = box[key]
        extra_kwargs[key] = {"low": low, "high": high}
    return ProbabilisticActor(
        module,
        in_keys={"params": ("uav", "params")},
        out_keys=SAMPLE,
        distribution_class=CompositeDistribution,
        distribution_kwargs={
            "distribution_map": distribution_map,
            "name_map": name_map,
            "extra_kwargs": extra_kwargs,
        },
        return_log_prob=True,
    )


def make_critic(env: TransformedEnv, hidden: int, centralised: bool) -> TensorDictModule:
    obs_dim = env.observation_spec["uav", "observation"].shape[-1]
    m = env.base_env._env.num_uavs
    net = MultiAgentMLP(
        n_agent_inputs=obs_dim,
        n_agent_outputs=1,
        n_agents=m,
        centralised=centralised,
        share_params=True,
        depth=2,
        num_cells=hidden,
        activation_class=nn.Tanh,
    )
    return TensorDictModule(net, in_keys=[("uav", "observation")], out_keys=[("uav", "state_value")])


class Greedy:
    """The trained actor as a policy for ``swarmrl.evaluate``: each distribution's mode for the
    global observation (every agent's), with every assignment allowed at the slot's start (the
    env's ``assignment_mask``), the joint action as the five arrays."""

    def __init__(self, actor: ProbabilisticActor, scenario: dict):
        self.actor = actor
        m, k, n = scenario["num_uavs"], scenario["num_users"], scenario["num_subcarriers"]
        self.m, self.mask = m, torch.ones(m, n, k + 1)

    @torch.no_grad()
    def __call__(self, observation):
        obs = torch.as_tensor(observation, dtype=torch.float32).expand(self.m, -1)
        td = TensorDict(
            {"uav": TensorDict({"observation": obs, "info": {"assignment_mask": self.mask}},
                               batch_size=[self.m])},
            batch_size=[],
        )
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            td = self.actor(td)
        sample = td["uav", "sample"]
        return (
            sample["assignment"].numpy(),
            sample["power_w"].double().numpy(),
            *(sample[key][:, 0].double().numpy() for key in CONTINUOUS[1:]),
        )


def evaluate(
    args: argparse.Namespace, actor: ProbabilisticActor, scenario: dict, out=sys.stdout
) -> dict:
    """``args.eval_episodes`` episodes of evaluation seed ``args.eval_seed``: the same episodes
    as ``eval --seed`` and ``swarmrl.evaluate(NAME, seed=...)``, so the figures compare paired."""
    e = swarmrl.evaluate(Greedy(actor, scenario), args.eval_episodes, args.eval_seed, args.config)
    n = args.eval_episodes
    summary = {
        "policy": f"torchrl-{args.algo}",
        "episodes": n,
        "seed": args.eval_seed,
        "metrics": {key: value for key, value in e.items() if isinstance(value, dict)
                    and "mean" in value},
        "fairness_carried": e["fairness_carried"],
        "repairs": e["repairs"],
        "per_episode_return": [ep["return"] for ep in e["episodes"]],
    }
    r = e["return"]
    print(f"{args.algo}: evaluation over {n} episodes of seed {args.eval_seed}: return "
          f"{r['mean']:.2f} ± {1.96 * r['std'] / math.sqrt(n):.2f} (95%), final fairness "
          f"{e['final_fairness']['mean']:.3f}, energy {e['energy_kj']['mean']:.1f} kJ", file=out)
    if args.eval_out:
        with open(args.eval_out, "w") as f:
            json.dump(summary, f, indent=1)
    return summary


def train(args: argparse.Namespace, out=sys.stdout) -> list[dict]:
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    env = make_env(args.config, args.seed)
    actor = make_actor(env, args.hidden)
    policy = TensorDictSequential(
        actor, TensorDictModule(lambda *samples: samples, in_keys=SAMPLE, out_keys=ACTION)
    )
    critic = make_critic(env, args.hidden, centralised=args.algo == "mappo")
    iterations = args.iterations if args.iterations is not None else 10**9
    collector = Collector(
        env,
        policy,
        frames_per_batch=args.frames_per_batch,
        total_frames=args.frames_per_batch * iterations if args.iterations is not None else -1,
        # What the policy's modules ask of the env (an InitTracker), added now as TorchRL 0.15
        # will by default.
        auto_register_policy_transforms=True,
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(args.frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=args.minibatch_size,
    )
    loss_module = ClipPPOLoss(
        actor_network=actor,
        critic_network=critic,
        clip_epsilon=args.clip_epsilon,
        entropy_bonus=False,
        normalize_advantage=False,
    )
    loss_module.set_keys(
        reward=env.reward_key,
        action=SAMPLE,
        value=("uav", "state_value"),
        done=("uav", "done"),
        terminated=("uav", "terminated"),
    )
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
    gae = loss_module.value_estimator
    optim = torch.optim.Adam(loss_module.parameters(), args.lr)

    log = []
    writer = None
    if args.log:
        log_file = open(args.log, "w", newline="")
        writer = csv.writer(log_file)
        writer.writerow(["iteration", "wall_s", "train_s", "frames", "episodes", "mean_return",
                         "eval_return", "eval_s", "env_steps_per_s", "update_samples_per_s"])
    start = time.monotonic()
    frames = 0
    eval_total_s = 0.0
    scenario = env.base_env._env.scenario
    last = time.monotonic()
    for iteration, batch in enumerate(collector):
        collect_s = time.monotonic() - last
        # The done flags per agent, as the value estimator expects them (the tutorial's step).
        shape = batch.get_item_shape(("next", env.reward_key))
        for key in ("done", "terminated"):
            batch.set(("next", "uav", key), batch.get(("next", key)).unsqueeze(-1).expand(shape))
        with torch.no_grad():
            gae(batch, params=loss_module.critic_network_params,
                target_params=loss_module.target_critic_network_params)
        buffer.extend(batch.reshape(-1))
        for _ in range(args.epochs):
            for _ in range(args.frames_per_batch // args.minibatch_size):
                sample = buffer.sample()
                losses = loss_module(sample)
                loss = losses["loss_objective"] + losses["loss_critic"]
                loss.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), args.max_grad_norm)
                optim.step()
                optim.zero_grad()
        collector.update_policy_weights_()
        update_s = time.monotonic() - last - collect_s
        frames += batch.numel()
        done = batch.get(("next", "uav", "done"))[..., 0, 0]
        returns = batch.get(("next", "uav", "episode_reward"))[..., 0, 0][done]
        eval_return, eval_s = float("nan"), 0.0
        if args.eval_every and (iteration + 1) % args.eval_every == 0:
            t0 = time.monotonic()
            e = swarmrl.evaluate(Greedy(actor, scenario), args.eval_during_episodes,
                                 args.eval_during_seed, args.config)
            eval_return, eval_s = e["return"]["mean"], time.monotonic() - t0
            eval_total_s += eval_s
        wall_s = time.monotonic() - start
        row = {
            "iteration": iteration + 1,
            "wall_s": round(wall_s, 2),
            # Training time: the wall time without the evaluations during training.
            "train_s": round(wall_s - eval_total_s, 2),
            "frames": frames,
            "episodes": int(done.sum()),
            "mean_return": float(returns.mean()) if returns.numel() else float("nan"),
            "eval_return": eval_return,
            "eval_s": round(eval_s, 2),
            # Env steps collected per second, and samples (agent-steps) trained on per second
            # (epochs × frames × M over the update's time).
            "env_steps_per_s": round(batch.numel() / collect_s, 1),
            "update_samples_per_s": round(
                args.epochs * batch.numel() * scenario["num_uavs"] / max(update_s, 1e-9), 1),
        }
        log.append(row)
        evaluated = "" if math.isnan(eval_return) else f", evaluation {eval_return:.3f}"
        print(f"{args.algo} iteration {row['iteration']}: {row['train_s']:.0f} s training, "
              f"{frames} frames, mean return {row['mean_return']:.3f} "
              f"over {row['episodes']} episodes{evaluated}", file=out, flush=True)
        if writer:
            writer.writerow(row.values())
            log_file.flush()
        last = time.monotonic()
        if iteration + 1 >= iterations:
            break
        if args.iterations is None and row["train_s"] >= 60.0 * args.minutes:
            break
    collector.shutdown()
    if writer:
        log_file.close()
    if args.save:
        torch.save(policy.state_dict(), args.save)
    if args.eval_episodes:
        evaluate(args, actor, scenario, out)
    return log


if __name__ == "__main__":
    train(parse_args())
