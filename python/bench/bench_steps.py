"""Slots per second through the binding (issue 14's performance figures).

    python python/bench/bench_steps.py [--seconds S]

Measures, on the paper's scenario (M = 3, K = 9, N = 3):
* one env, `Env.step` from Python with preallocated arrays (the Python call included), and
  the same slots stepped inside one Rust call (`step_repeat`): the difference is what the
  boundary costs per step;
* `VecEnv(64).step` with batched arrays, and the same inside one Rust call;
* the PettingZoo `ParallelEnv.step` (dicts per agent), for comparison.
The NumPy implementation of the same model, measured on this machine: 5,600 slots/s for one
env, 115,000 slots/s for 64 envs at once (the issue's baseline).
"""

import argparse
import time

import numpy as np

import swarmrl
from swarmrl import _core


def rate(fn, slots_per_call, seconds):
    fn()  # warm up
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(100):
            fn()
        calls += 100
    return calls * slots_per_call / (time.perf_counter() - start)


def heuristic_action(obs):
    p = swarmrl.Policy("heuristic")
    p.reset(0)
    a, power, speed, az, polar = p.act(obs)
    return (np.array(a, np.int64), np.array(power), np.array(speed), np.array(az),
            np.array(polar))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3.0)
    s = ap.parse_args().seconds

    env = _core.Env()
    env.reset(0)
    action = heuristic_action(np.array(env.observation()))

    def one():
        _, done = env.step(*action)
        if done:
            env.reset(1)

    single = rate(one, 1, s)
    inside = rate(lambda: env.step_repeat(100, 1), 100, s)

    e = 64
    vec = _core.VecEnv(e, None, None, seed=0)
    batch = tuple(np.ascontiguousarray(np.broadcast_to(x, (e,) + x.shape)) for x in action)
    vec.step(*batch)
    vec_rate = rate(lambda: vec.step(*batch), e, s)
    vec_inside = rate(lambda: vec.step_repeat(10), 10 * e, s)

    pz = swarmrl.parallel_env()
    pz.reset(seed=0)
    a, power, speed, az, polar = action
    actions = {f"uav_{m}": {"assignment": a[m], "power_w": power[m], "speed_mps": speed[m:m + 1],
                            "azimuth_rad": az[m:m + 1], "polar_rad": polar[m:m + 1]}
               for m in range(3)}

    def pz_step():
        if not pz.agents:
            pz.reset()
        pz.step(actions)

    pz_rate = rate(pz_step, 1, s)

    print(f"one env, Env.step from Python:   {single:10.0f} slots/s "
          f"({single / 5600:.0f}x NumPy's 5,600; target >= 110,000)")
    print(f"one env, inside one Rust call:    {inside:10.0f} slots/s "
          f"(boundary: {1e6 / single - 1e6 / inside:.2f} us of {1e6 / single:.2f} us per step, "
          f"{100 * (1 - single / inside):.0f}%)")
    print(f"VecEnv(64).step from Python:      {vec_rate:10.0f} slots/s "
          f"({vec_rate / 115000:.1f}x NumPy's 115,000; target >= 3x)")
    print(f"VecEnv(64), inside one Rust call: {vec_inside:10.0f} slots/s "
          f"(boundary {100 * (1 - vec_rate / vec_inside):.0f}% of a step)")
    print(f"ParallelEnv.step (dicts):         {pz_rate:10.0f} slots/s")


if __name__ == "__main__":
    main()
