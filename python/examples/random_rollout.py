"""One episode of the paper's scenario with random valid actions, through PettingZoo's API.

    python python/examples/random_rollout.py
"""

import numpy as np

import swarmrl

env = swarmrl.parallel_env()  # the paper's Table 1; e.g. parallel_env(num_users=12)
observations, infos = env.reset(seed=0)
rng = np.random.default_rng(0)
episode_return = 0.0
while env.agents:
    actions = env.sample_actions(rng)  # eq. 33 holds: no GU is served twice in a slot
    observations, rewards, terminations, truncations, infos = env.step(actions)
    episode_return += rewards["uav_0"]
info = infos["uav_0"]
print(f"return {episode_return:.3f} over {info['slot']} slots, final fairness "
      f"{info['fairness']:.3f}, energy in the last slot {info['energy_j']:.1f} J")
print("metrics:", {k: round(v, 3) for k, v in env.episode_metrics().items()})
print("heuristic, 10 episodes:", swarmrl.evaluate("heuristic", episodes=10)["return"])
