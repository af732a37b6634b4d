"""The Python package against PettingZoo's and Gymnasium's contracts, the golden values, its
own seeds and every error path. Run by deploy/test.sh in the virtualenv it makes."""

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from pettingzoo.test import parallel_api_test, parallel_seed_test

import swarmrl

REPO = Path(__file__).resolve().parents[2]
GOLDEN = Path(os.environ.get("SWARMRL_GOLDEN", REPO.parent / "shared/reference/golden.json"))
TOL = 1e-9  # golden.json's: |got - expected| / max(|expected|, 1)


def close(got, expected):
    return abs(got - expected) / max(abs(expected), 1.0) <= TOL


@pytest.fixture(scope="module")
def golden():
    return json.loads(GOLDEN.read_text())


# --- PettingZoo / Gymnasium contracts -----------------------------------------------------


def test_pettingzoo_parallel_api():
    # Random samples of the Dict space break eq. 33 and the power budget: the default repairs
    # them (issue 42).
    parallel_api_test(swarmrl.parallel_env(), num_cycles=300)


def test_the_first_loop_a_pettingzoo_user_writes_runs_and_strict_mode_refuses_it():
    env = swarmrl.parallel_env(slots_per_episode=20)
    env.reset(seed=0)
    for a in env.possible_agents:
        env.action_space(a).seed(7)
    counted = {"assignments_idled": 0, "power_scaled": 0, "angles_repaired": 0}
    slots = 0
    while env.agents:
        actions = {a: env.action_space(a).sample() for a in env.agents}
        *_, infos = env.step(actions)
        slots += 1
        for key, n in infos["uav_0"]["repairs"].items():
            counted[key] += n
    assert slots == 20
    # Three UAVs drawing 3 of 10 options each collide, and three uniform powers in [0, 1]
    # sum past p_max = 1 most of the time: both rules were used.
    assert counted["assignments_idled"] > 0 and counted["power_scaled"] > 0, counted
    strict = swarmrl.parallel_env(invalid_actions="raise")
    strict.reset(seed=0)
    for a in strict.possible_agents:
        strict.action_space(a).seed(7)
    with pytest.raises(ValueError, match="already served|p_max|budget"):
        for _ in range(20):
            strict.step({a: strict.action_space(a).sample() for a in strict.agents})


def test_pettingzoo_parallel_api_at_thirty_uavs():
    # deploy/scale/m30.toml (issue 41): 30 UAVs starting on a grid, 90 GUs, a 4.7 km area.
    env = swarmrl.parallel_env(REPO / "deploy/scale/m30.toml")
    assert len(env.possible_agents) == 30
    obs, _ = env.reset(seed=2)
    assert obs["uav_0"].shape == (2 * 90 + 6 * 30 + 1,)
    parallel_api_test(env, num_cycles=60)


@pytest.mark.parametrize("extras", [False, True])
def test_every_observation_lies_in_the_observation_space(extras):
    # Issue 42: the space's real bounds (SPEC §6), not (-inf, inf); random actions of the
    # env's own space, speeds at the limits and the box biting included.
    env = swarmrl.parallel_env(observation_extras=extras, slots_per_episode=40)
    space = env.observation_space("uav_0")
    assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))
    assert space.low.min() >= -1.0 - 1e-6 and space.high[: 2 * 9 + 6 * 3 + 1].max() <= 1.0 + 1e-6
    for a in env.possible_agents:
        env.action_space(a).seed(3)
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        assert space.contains(obs["uav_0"])
        while env.agents:
            actions = {a: env.action_space(a).sample() for a in env.agents}
            for a in actions.values():
                a["speed_mps"][:] = env.scenario["v_max_mps"]  # full speed into the walls
            obs, *_ = env.step(actions)
            assert space.contains(obs["uav_0"]), obs["uav_0"]
    v = swarmrl.VecEnv(4, seed=1, observation_extras=extras)
    batch, _ = v.reset()
    v.action_space.seed(5)
    for _ in range(50):
        assert v.observation_space.contains(np.array(batch))
        batch, *_ = v.step(v.action_space.sample())


def test_pettingzoo_seed_test():
    parallel_seed_test(lambda: swarmrl.parallel_env(), num_cycles=100)


def test_an_episode_is_truncated_at_the_time_limit_and_agents_leave():
    env = swarmrl.parallel_env(slots_per_episode=7)
    obs, infos = env.reset(seed=1)
    assert env.agents == ["uav_0", "uav_1", "uav_2"]
    assert set(infos["uav_0"]["action_mask"]) == {
        "assignment", "power_w", "speed_mps", "azimuth_rad", "polar_rad"}
    rng = np.random.default_rng(0)
    for t in range(1, 8):
        obs, rew, term, trunc, infos = env.step(env.sample_actions(rng))
        assert not any(term.values())
        assert all(v == (t == 7) for v in trunc.values())
        assert len(set(rew.values())) == 1  # the shared reward
        info = infos["uav_1"]
        assert info["slot"] == t
        assert info["reward"] == pytest.approx(rew["uav_1"])
        assert info["user_rates"].shape == (9,) and info["uav_energy_j"].shape == (3,)
        assert info["eta"] == pytest.approx(
            info["fairness"] * info["sum_rate"] / info["energy_j"])
        for a in env.possible_agents:
            assert env.observation_space(a).contains(obs[a])
    assert env.agents == []
    with pytest.raises(ValueError, match="episode is over"):
        env.step({})
    assert env.episode_metrics()["slots"] == 7


def test_vec_env_is_a_gymnasium_vector_env_with_same_step_autoreset():
    v = swarmrl.VecEnv(4, seed=3, slots_per_episode=5)
    assert v.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    obs, info = v.reset()
    assert obs.shape == (4, v.single_observation_space.shape[0]) and info == {}
    assert v.observation_space.contains(np.array(obs))
    assert all(v.single_observation_space.contains(o) for o in np.array(obs))
    rng = np.random.default_rng(0)
    for t in range(1, 11):
        actions = sample_batch(v, rng)
        obs, rew, term, trunc, infos = v.step(actions)
        assert rew.shape == (4,) and not term.any()
        assert trunc.all() == (t % 5 == 0) and trunc.any() == (t % 5 == 0)
        if t % 5 == 0:
            assert infos["_final_obs"].all() and infos["_final_info"].all()
            assert infos["final_info"][2]["slots"] == 5
            assert infos["final_info"][2]["episode"] == t // 5 - 1
            # The reset observation is shown; the final one is apart.
            assert not np.array_equal(infos["final_obs"][2], obs[2])
        else:
            assert infos == {}
    assert v.episodes() == [2, 2, 2, 2]


def sample_batch(v, rng):
    s = v.scenario
    e, m, k, n = v.num_envs, s["num_uavs"], s["num_users"], s["num_subcarriers"]
    share = rng.dirichlet(np.ones(n + 1), size=(e, m))[..., :n]
    return {
        "assignment": np.stack([swarmrl.sample_assignment(rng, m, k, n) for _ in range(e)]),
        "power_w": share * s["p_max_w"],
        "speed_mps": rng.uniform(0, s["v_max_mps"], (e, m)),
        "azimuth_rad": rng.uniform(0, 2 * math.pi, (e, m)),
        "polar_rad": rng.uniform(math.pi / 3, 2 * math.pi / 3, (e, m)),
    }


def test_vec_env_arrays_are_views_of_rust_buffers():
    v = swarmrl.VecEnv(8, seed=0)
    obs, _ = v.reset()
    pointer = obs.__array_interface__["data"][0]
    rng = np.random.default_rng(1)
    before = np.array(obs)
    obs2, rew, _, trunc, _ = v.step(sample_batch(v, rng))
    assert obs2 is obs and obs2.__array_interface__["data"][0] == pointer
    assert not np.array_equal(before, obs)  # overwritten in place
    for a in (obs, rew, trunc):
        assert not a.flags.writeable
        with pytest.raises(ValueError):
            a[0] = 0


def test_gymnasium_space_samples_step_by_default():
    v = swarmrl.VecEnv(3, seed=0)
    v.reset()
    v.action_space.seed(0)
    for _ in range(5):
        v.step(v.action_space.sample())
    repairs = v.info(0)["repairs"]
    assert repairs["power_scaled"] + repairs["assignments_idled"] > 0


# --- the golden values through the binding --------------------------------------------------


def test_los_probability_and_path_loss(golden):
    for c in golden["los_probability"]:
        assert close(swarmrl.los_probability(c["d2d_m"], c["h_m"]), c["p_los"]), c
    for c in golden["path_loss_db"]:
        los, nlos = swarmrl.path_losses_db(c["d2d_m"], c["h_m"], c["fc_ghz"])
        assert close(los, c["los_db"]) and close(nlos, c["nlos_db"]), c
        args = (c["d2d_m"], c["h_m"], c["fc_ghz"])
        extra = c["obstruction_extra_db"]
        assert close(swarmrl.mean_path_loss_db(*args, False, extra), c["mean_db"])
        assert close(swarmrl.mean_path_loss_db(*args, True, extra), c["obstructed_mean_db"])


def test_propulsion_energy_and_jain(golden):
    for c in golden["propulsion_energy_j"]:
        e = lambda **kw: swarmrl.propulsion_energy_j(c["v"], c["v_prev"], c["ts_s"], **kw)
        assert close(e(acceleration_energy="tangential"), c["energy_j"]), c
        assert close(e(acceleration_energy="full"), c["energy_j_full_accel"]), c
        assert close(
            e(acceleration_energy="tangential", descent_recovers_energy=True),
            c["energy_j_descent_recovers"],
        ), c
    for c in golden["jain"]:
        assert close(swarmrl.jain_index(c["x"]), c["jain"]), c


def test_slot_cases(golden):
    for c in golden["slots"]:
        uav, users = np.array(c["uav_pos"]), np.array(c["user_pos"])
        gains = np.empty((len(uav), len(users)))
        for m, q in enumerate(uav):
            for k, u in enumerate(users):
                d2d = math.hypot(q[0] - u[0], q[1] - u[1])
                loss = swarmrl.mean_path_loss_db(
                    d2d, q[2], c["fc_ghz"], bool(c["obstructed"][k]), c["obstruction_extra_db"])
                gains[m, k] = c["fading_power_gain_by_uav_user"][m][k] * 10 ** (-loss / 10)
        rates, sum_rate = swarmrl.user_rates(
            np.array(c["assign_user_by_uav_channel"], dtype=np.int64),
            np.array(c["power_w"]), gains, c["noise_dbm"])
        for got, expected in zip(rates, c["rate_bits_per_hz_by_user"]):
            assert close(got, expected)
        assert close(sum_rate, c["sum_rate"])
        fairness = swarmrl.jain_index(list(rates))
        assert close(fairness, c["jain_this_slot_only"])
        for reading, key in (("tangential", ""), ("full", "_full_accel")):
            energy = sum(
                swarmrl.propulsion_energy_j(v, vp, c["ts_s"], acceleration_energy=reading)
                for v, vp in zip(c["uav_velocity"], c["uav_velocity_prev"]))
            assert close(energy, c["swarm_energy_j" + key])
            assert close(fairness * sum_rate / energy, c["eta" + key])


# --- determinism ----------------------------------------------------------------------------


def rollout(env, seed, slots=20):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs["uav_0"].copy()]
    for _ in range(slots):
        obs, rew, *_ = env.step(env.sample_actions(rng))
        out.append(np.append(obs["uav_0"], rew["uav_0"]))
    return out


def test_same_seed_same_episode_other_seed_other_episode():
    a = rollout(swarmrl.parallel_env(), 5)
    b = rollout(swarmrl.parallel_env(), 5)
    c = rollout(swarmrl.parallel_env(), 6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])

    def vec_run(seed):
        v = swarmrl.VecEnv(3, seed=seed)
        v.reset()
        rng = np.random.default_rng(0)
        return [np.array(v.step(sample_batch(v, rng))[0]) for _ in range(70)]

    assert all(np.array_equal(x, y) for x, y in zip(vec_run(2), vec_run(2)))
    assert not np.array_equal(vec_run(2)[0], vec_run(3)[0])


def step_with(env, obs, policy):
    """One parallel_env step with the Rust policy's joint action (raise mode checks it)."""
    policy.reset(0)
    assignment, power, speed, azimuth, polar = policy.act(obs["uav_0"])
    env.step({
        a: {"assignment": assignment[m], "power_w": power[m], "speed_mps": [speed[m]],
            "azimuth_rad": [azimuth[m]], "polar_rad": [polar[m]]}
        for m, a in enumerate(env.agents)
    })


def test_policies_and_evaluate_are_deterministic():
    e1 = swarmrl.evaluate("heuristic", episodes=3, seed=4)
    e2 = swarmrl.evaluate("heuristic", episodes=3, seed=4)
    assert e1["return"] == e2["return"] and len(e1["episodes"]) == 3
    r = swarmrl.evaluate("random", episodes=3, seed=4)
    assert e1["return"]["mean"] > r["return"]["mean"]
    env = swarmrl.parallel_env()
    obs, _ = env.reset(seed=0)
    step_with(env, obs, swarmrl.Policy("heuristic-loiter"))  # valid in raise mode


class RustPolicyInPython:
    """A Rust policy driven from Python, as any Python policy is: reset(seed), act(obs)."""

    def __init__(self, name, as_dict=False):
        self.policy, self.as_dict, self.calls = swarmrl.Policy(name), as_dict, 0

    def reset(self, seed):
        self.policy.reset(seed)

    def act(self, observation):
        self.calls += 1
        a, p, v, az, po = self.policy.act(observation)
        if not self.as_dict:
            return a, p, v, az, po
        return {
            f"uav_{m}": {"assignment": a[m], "power_w": p[m], "speed_mps": [v[m]],
                         "azimuth_rad": az[m], "polar_rad": np.array([po[m]])}
            for m in range(len(v))
        }


@pytest.mark.parametrize("name", ["heuristic", "random"])
@pytest.mark.parametrize("as_dict", [False, True])
def test_a_python_policy_is_evaluated_on_the_same_episodes_as_a_rust_one(name, as_dict):
    # The Rust policy through the Python path gives the Rust evaluation exactly: the same
    # episode seeds and, for random, the same per-episode policy seeds through reset.
    rust = swarmrl.evaluate(name, episodes=4, seed=9, slots_per_episode=12)
    wrapped = RustPolicyInPython(name, as_dict)
    python = swarmrl.evaluate(wrapped, episodes=4, seed=9, slots_per_episode=12)
    assert python["episodes"] == rust["episodes"]
    assert python["final_rates"] == rust["final_rates"]
    assert python["fairness_carried"] == rust["fairness_carried"]
    assert python["repairs"] == {"assignments_idled": 0, "power_scaled": 0, "angles_repaired": 0}
    assert wrapped.calls == 4 * 12
    other = swarmrl.evaluate(RustPolicyInPython(name), episodes=4, seed=10, slots_per_episode=12)
    assert other["episodes"] != rust["episodes"]


def test_a_python_policys_invalid_actions_are_repaired_or_refused_and_its_errors_raised():
    m, n, t = 3, 3, 10

    def greedy(observation):  # every (UAV, subcarrier) on GU 0, each at full power
        return (np.zeros((m, n), np.int64), np.ones((m, n)), np.full(m, 5.0),
                np.full(m, 7.0), np.full(m, 1.5))

    e = swarmrl.evaluate(greedy, episodes=2, seed=0, slots_per_episode=t)
    # Per slot: GU 0 stays with (uav_0, subcarrier 0) and the other M·N − 1 go idle; every
    # UAV's 3 W is scaled onto p_max = 1 W; each azimuth of 7 rad is wrapped into [0, 2π).
    assert e["repairs"] == {"assignments_idled": 2 * t * (m * n - 1),
                            "power_scaled": 2 * t * m, "angles_repaired": 2 * t * m}
    assert len(e["episodes"]) == 2 and e["return"]["mean"] > 0
    with pytest.raises(ValueError, match="policy `python` in episode 0, slot 1"):
        swarmrl.evaluate(greedy, episodes=2, slots_per_episode=t, invalid_actions="raise")

    calls = []

    def failing(observation):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("boom")
        return greedy(observation)

    with pytest.raises(RuntimeError, match="boom"):
        swarmrl.evaluate(failing, episodes=5, slots_per_episode=t)
    assert len(calls) == 3  # stopped at the slot that raised
    with pytest.raises(ValueError, match="`power_w` has shape"):
        swarmrl.evaluate(lambda o: (np.zeros((m, n)), np.ones((m, 2)), *greedy(o)[2:]),
                         episodes=1)
    with pytest.raises(TypeError, match="must return"):
        swarmrl.evaluate(lambda o: None, episodes=1)
    with pytest.raises(TypeError, match="a callable or an object with act"):
        swarmrl.evaluate(42, episodes=1)
    with pytest.raises(ValueError, match="lacks agents"):
        swarmrl.evaluate(lambda o: {"uav_0": {}}, episodes=1)
    with pytest.raises(ValueError, match='invalid_actions must be "raise" or "repair"'):
        swarmrl.evaluate(greedy, episodes=1, invalid_actions="ignore")


def test_evaluate_reports_the_fairness_carried_across_episodes():
    e = swarmrl.evaluate("random", episodes=5, seed=2)
    rates = np.array(e["final_rates"])
    assert rates.shape == (5, 9)
    # Each episode's own fairness is Jain over its own rates (reset per episode, SPEC §4).
    jain = lambda x: x.sum() ** 2 / (len(x) * (x ** 2).sum())
    for episode, r in zip(e["episodes"], rates):
        assert abs(episode["final_fairness"] - jain(r)) < 1e-12
    # Carried: every GU's rate summed over the episodes first (SPEC §8).
    c = e["fairness_carried"]
    assert abs(c["value"] - jain(rates.sum(axis=0))) < 1e-12
    assert c["ci95_low"] <= c["value"] <= c["ci95_high"] and c["resamples"] == 1000
    assert c["value"] > e["final_fairness"]["mean"]


def test_heuristic_fair_trades_return_for_fairness_and_names_its_errors():
    # Independent of the Rust tests: a small margin holds back every GU served above the mean,
    # so on the same episodes fairness rises above heuristic-loiter's and the return falls.
    loiter = swarmrl.evaluate("heuristic-loiter", episodes=4, seed=3)
    fair = swarmrl.evaluate("heuristic-fair:0.1", episodes=4, seed=3)
    assert fair["final_fairness"]["mean"] > loiter["final_fairness"]["mean"] + 0.05
    assert fair["return"]["mean"] < loiter["return"]["mean"]
    assert swarmrl.evaluate("heuristic-fair", episodes=4, seed=3)["return"] == fair["return"]
    for bad in ("heuristic-fair:-1", "heuristic-fair:x", "heuristic-fair:nan"):
        with pytest.raises(ValueError, match="margin"):
            swarmrl.evaluate(bad, episodes=1)
    # As a Policy it reads the served shares from the observation: it needs the extras.
    with pytest.raises(ValueError, match="observation_extras"):
        swarmrl.Policy("heuristic-fair")
    env = swarmrl.parallel_env(observation_extras=True)
    obs, _ = env.reset(seed=0)
    step_with(env, obs, swarmrl.Policy("heuristic-fair:0.5", overrides={"observation_extras": True}))


# --- the mask (eq. 33) --------------------------------------------------------------------


def satisfies_eq33(assignment, k):
    served = [int(u) for u in np.ravel(assignment) if 0 <= u < k]
    return len(served) == len(set(served)) and all(0 <= u <= k for u in np.ravel(assignment))


def test_every_sampled_joint_assignment_satisfies_eq33():
    rng = np.random.default_rng(11)
    for m, k, n in [(3, 9, 3), (4, 5, 3), (2, 2, 4), (10, 100, 3)]:
        for _ in range(200):
            a = swarmrl.sample_assignment(rng, m, k, n)
            assert a.shape == (m, n) and satisfies_eq33(a, k)
        logits = rng.normal(size=(m, n, k + 1)) * 3
        for _ in range(50):
            assert satisfies_eq33(swarmrl.sample_assignment(rng, m, k, n, logits), k)
    # With more subcarriers than GUs, the GUs run out and the rest is idle.
    a = swarmrl.sample_assignment(rng, 2, 2, 4)
    assert (a == 2).sum() >= 6


def test_sampled_actions_are_accepted_in_raise_mode_for_whole_episodes():
    env = swarmrl.parallel_env(num_users=4, slots_per_episode=30)
    rng = np.random.default_rng(2)
    for seed in range(3):
        env.reset(seed=seed)
        while env.agents:
            actions = env.sample_actions(rng)
            joint = np.stack([actions[a]["assignment"] for a in env.agents])
            assert satisfies_eq33(joint, 4)
            *_, infos = env.step(actions)
            assert infos["uav_0"]["repairs"] == {
                "assignments_idled": 0,
                "power_scaled": 0,
                "angles_repaired": 0,
            }


def test_assignment_mask():
    mask = swarmrl.assignment_mask(5, 3, taken=[1, 4])
    assert mask.shape == (3, 6) and mask.dtype == np.int8
    assert (mask[:, [1, 4]] == 0).all() and (mask[:, [0, 2, 3, 5]] == 1).all()


# --- errors: every one a ValueError (or TypeError) naming its cause ---------------------------


def test_config_errors_name_the_field(tmp_path):
    with pytest.raises(ValueError, match=r"field `num_users`.*expected usize"):
        swarmrl.parallel_env(num_users="x")
    with pytest.raises(ValueError, match=r"unknown field `num_userz`"):
        swarmrl.parallel_env(num_userz=3)
    with pytest.raises(ValueError, match=r"config field `slot_s`"):
        swarmrl.VecEnv(2, {"slot_s": -1.0})
    with pytest.raises(ValueError, match=r"`obstruction.count`"):
        swarmrl.parallel_env(obstruction={"count": "two"})
    with pytest.raises(ValueError, match=r"uav_initial_positions_m"):
        swarmrl.parallel_env(num_uavs=4)
    with pytest.raises(ValueError, match=r"no-such.toml"):
        swarmrl.parallel_env(tmp_path / "no-such.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[env\nnum_users = 3\n")
    with pytest.raises(ValueError, match=r"bad.toml"):
        swarmrl.parallel_env(bad)
    with pytest.raises(TypeError, match=r"config must be None, a dict or a path"):
        swarmrl.parallel_env(42)
    with pytest.raises(TypeError, match=r"`num_users`.*not a config value"):
        swarmrl.parallel_env(num_users=object())


def test_config_from_a_run_file_dict_and_overrides(tmp_path):
    run = tmp_path / "run.toml"
    run.write_text("[env]\nnum_users = 12\n[mahppo]\nlearning_rate = 0.001\n")
    assert swarmrl.parallel_env(run).num_users == 12
    assert swarmrl.parallel_env(str(run), num_users=6).num_users == 6
    assert swarmrl.parallel_env({"num_users": np.int64(7)}).num_users == 7
    resolved = swarmrl.resolve_config(REPO / "deploy/default.toml")
    assert resolved["num_users"] == 9 and resolved["acceleration_energy"] == "full"
    assert swarmrl.resolve_config(obstruction={"count": 0})["obstruction"]["side_m"] == 150.0
    # A run file that extends another takes the other's [env] (fast.toml → … → tuned.toml).
    assert swarmrl.resolve_config(REPO / "deploy/fast.toml")["observation_extras"] is True
    (tmp_path / "a.toml").write_text('extends = "b.toml"\n')
    (tmp_path / "b.toml").write_text('extends = "a.toml"\n')
    with pytest.raises(ValueError, match="is a cycle"):
        swarmrl.resolve_config(tmp_path / "a.toml")


def valid_actions(env, rng=None):
    return env.sample_actions(np.random.default_rng(0) if rng is None else rng)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a: a["uav_1"].update(assignment=a["uav_0"]["assignment"].copy()), "already served"),
        (lambda a: a["uav_0"].update(power_w=np.array([0.5, 0.5, 0.5])), "p_max|budget"),
        (lambda a: a["uav_0"].update(power_w=np.array([-0.1, 0.0, 0.0])), "uav_0|UAV 0"),
        (lambda a: a["uav_2"].update(polar_rad=[0.1]), "UAV 2|uav_2"),
        (lambda a: a["uav_2"].update(speed_mps=[float("nan")]), "UAV 2|uav_2"),
        (lambda a: a["uav_0"].update(assignment=np.array([0, 1, 10])), "not a GU"),
        (lambda a: a["uav_0"].update(assignment=np.array([0, 1])), "assignment must be 3"),
        (lambda a: a["uav_0"].update(power_w=np.zeros(4)), "power_w must have shape"),
        (lambda a: a["uav_0"].pop("speed_mps"), "'speed_mps' is missing"),
        (lambda a: a["uav_0"].update(thrust=1.0), "unknown action keys"),
        (lambda a: a.pop("uav_1"), "missing \\['uav_1'\\]"),
        (lambda a: a.update(uav_9={}), "unknown \\['uav_9'\\]"),
    ],
)
def test_invalid_actions_raise_and_change_nothing(change, message):
    env = swarmrl.parallel_env(invalid_actions="raise")
    env.reset(seed=0)
    before = env.state()
    actions = valid_actions(env)
    # A duplicate must be a real one: make uav_0 serve someone.
    actions["uav_0"]["assignment"] = np.array([0, 1, 2])
    actions["uav_1"]["assignment"] = np.array([3, 9, 9])
    actions["uav_2"]["assignment"] = np.array([9, 9, 9])
    change(actions)
    with pytest.raises(ValueError, match=message):
        env.step(actions)
    assert np.array_equal(before, env.state())


def test_repair_mode_idles_duplicates_scales_power_and_brings_angles_into_range():
    env = swarmrl.parallel_env()
    env.reset(seed=0)
    actions = valid_actions(env)
    actions["uav_0"].update(assignment=np.array([4, 4, 5]), power_w=np.array([1.0, 1.0, 2.0]))
    actions["uav_1"].update(assignment=np.array([5, 9, 9]), azimuth_rad=[-0.5])
    actions["uav_2"].update(assignment=np.array([9, 9, 9]), polar_rad=[0.0])
    *_, infos = env.step(actions)
    assert infos["uav_0"]["repairs"] == {
        "assignments_idled": 2,
        "power_scaled": 1,
        "angles_repaired": 2,
    }
    # The repaired action is the one the rule names: the same step in strict mode.
    strict = swarmrl.parallel_env(invalid_actions="raise")
    strict.reset(seed=0)
    fixed = valid_actions(strict)
    fixed["uav_0"].update(assignment=np.array([4, 9, 5]), power_w=np.array([0.25, 0.25, 0.5]))
    fixed["uav_1"].update(assignment=np.array([9, 9, 9]), azimuth_rad=[2 * math.pi - 0.5])
    # π/3 as Rust's FRAC_PI_3 rounds it (math.pi / 3 is one ulp below).
    fixed["uav_2"].update(assignment=np.array([9, 9, 9]), polar_rad=[float("1.0471975511965977462")])
    strict.step(fixed)
    assert np.array_equal(env.state(), strict.state())
    # What cannot be repaired still raises.
    actions["uav_0"].update(speed_mps=[float("nan")])
    with pytest.raises(ValueError):
        env.step(actions)


def test_other_errors():
    with pytest.raises(ValueError, match="invalid_actions"):
        swarmrl.parallel_env(invalid_actions="ignore")
    with pytest.raises(ValueError, match="num_envs"):
        swarmrl.VecEnv(0)
    with pytest.raises(ValueError, match="seed"):
        swarmrl.parallel_env().reset(seed=-1)
    with pytest.raises(ValueError, match="seed"):
        swarmrl.VecEnv(2, seed=2**70)
    with pytest.raises(ValueError, match="episodes"):
        swarmrl.evaluate("heuristic", episodes=-1)
    with pytest.raises(ValueError, match="at most"):
        swarmrl.evaluate("heuristic", episodes=2**63)
    with pytest.raises(ValueError, match="more than the"):
        swarmrl.VecEnv(10**12)  # an allocation failure would abort the interpreter
    with pytest.raises(ValueError, match="at least one UAV"):
        swarmrl.user_rates(np.zeros((0, 0), np.int64), np.zeros((0, 0)), np.zeros((0, 0)), -1.0)
    with pytest.raises(ValueError, match="unknown policy"):
        swarmrl.Policy("greedy")
    with pytest.raises(ValueError, match="episode"):
        swarmrl.evaluate("heuristic", episodes=0)
    with pytest.raises(ValueError, match="observation"):
        swarmrl.Policy("heuristic").act(np.zeros(3))
    v = swarmrl.VecEnv(2)
    good = sample_batch(v, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"`assignment` has shape"):
        v.step(dict(good, assignment=good["assignment"][:1]))
    # A polar angle out of range: strict mode names the env; the default clips it.
    bad = dict(good, polar_rad=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="env 0"):
        swarmrl.VecEnv(2, invalid_actions="raise").step(bad)
    v.step(bad)
    assert v.info(0)["repairs"]["angles_repaired"] == 3
    with pytest.raises(ValueError, match="actions must be a dict"):
        v.step([1, 2, 3])
    with pytest.raises(ValueError, match="does not exist"):
        v.info(5)
    with pytest.raises(ValueError, match="already served"):
        swarmrl.user_rates(np.array([[1, 1]]), np.ones((1, 2)), np.ones((1, 3)), -100.0)


def test_the_readme_snippet_runs_as_printed(monkeypatch, capsys):
    text = (REPO / "python" / "README.md").read_text()
    section = text.split("## Use\n", 1)[1]
    snippet = section.split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(REPO)  # the snippet names deploy/default.toml, as from the repository root
    exec(compile(snippet, "python/README.md", "exec"), {})
    assert "'mean'" in capsys.readouterr().out


def test_any_value_in_any_config_field_makes_an_env_or_a_named_error():
    """Fuzz-style, like the Rust run-config test: random values of every kind in every field
    either make an env that steps, or raise ValueError/TypeError naming the field — never a
    panic (pyo3's PanicException is a BaseException, which this test would not catch)."""
    rng = np.random.default_rng(2026)
    fields = swarmrl.resolve_config()
    kinds = [
        lambda: int(rng.choice([-1, 0, 1, 2, 3, 7, 10**6, 2**40, 2**63 - 1])),
        lambda: float(rng.choice([-1.0, 0.0, 0.5, 1.0, 3.0, 1e9, float("nan"), float("inf")])),
        lambda: bool(rng.integers(2)),
        lambda: str(rng.choice(["", "full", "none", "rician", "tangential", "x"])),
        lambda: [float(x) for x in rng.uniform(-10, 2000, int(rng.integers(0, 4)))],
        lambda: {"count": int(rng.integers(-1, 4))},
    ]
    made = refused = 0
    for field in fields:
        for _ in range(12):
            value = kinds[int(rng.integers(len(kinds)))]()
            try:
                env = swarmrl.parallel_env(invalid_actions="repair", **{field: value})
            except (ValueError, TypeError) as e:
                assert field.split(".")[0] in str(e) or "config" in str(e), (field, value, e)
                refused += 1
                continue
            made += 1
            s = env.scenario
            if s["num_uavs"] * max(s["num_users"], s["num_subcarriers"]) <= 2000:
                env.reset(seed=0)
                env.step(env.sample_actions(np.random.default_rng(0)))
    assert made > 20 and refused > 100, (made, refused)
