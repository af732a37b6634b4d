"""The env as TorchRL uses it (issue 42): ``infos="flat"`` through ``PettingZooWrapper`` and
``check_env_specs``, and a few iterations of python/examples/torchrl_mappo.py (MAPPO and IPPO).
TorchRL is a requirement of the test virtualenv (deploy/python-env.sh); under ``CI=true`` its
absence fails these tests instead of skipping them."""

import importlib.util
import io
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

import swarmrl

REPO = Path(__file__).resolve().parents[2]

if importlib.util.find_spec("torchrl") is None:
    if os.environ.get("CI") == "true":
        raise ImportError("torchrl is not installed: deploy/python-env.sh installs it (CI=true)")
    pytest.skip("torchrl is not installed (deploy/python-env.sh installs it)", allow_module_level=True)

import torch  # noqa: E402
from torchrl.envs import PettingZooWrapper, check_env_specs  # noqa: E402


def test_flat_infos_hold_the_nested_ones_as_fixed_shape_arrays():
    nested = swarmrl.parallel_env(slots_per_episode=5)
    flat = swarmrl.parallel_env(slots_per_episode=5, infos="flat")
    _, reset_infos = flat.reset(seed=3)
    nested.reset(seed=3)
    m, k, n = flat.num_uavs, flat.num_users, flat.num_subcarriers
    shapes = None
    for a in flat.possible_agents:
        flat.action_space(a).seed(11)
    for _ in range(5):
        # Raw space samples: they need repairs, so the repair counts are not all zero.
        actions = {a: flat.action_space(a).sample() for a in flat.agents}
        *_, n_infos = nested.step(actions)
        *_, f_infos = flat.step(actions)
        got, want = f_infos["uav_1"], n_infos["uav_1"]
        if shapes is None:
            # The reset's infos have the step's entries, shapes and dtypes (TorchRL builds its
            # info specs from the reset's).
            shapes = {key: (v.shape, v.dtype) for key, v in got.items()}
            assert {key: (v.shape, v.dtype) for key, v in reset_infos["uav_0"].items()} == shapes
        assert {key: (v.shape, v.dtype) for key, v in got.items()} == shapes
        assert all(isinstance(v, np.ndarray) for v in got.values())
        assert "action_mask" not in got and "repairs" not in got
        for name, count in want["repairs"].items():
            assert got[f"repairs_{name}"] == count
        for name in want["interventions"][0]:
            assert got[f"interventions_{name}"].tolist() == [u[name] for u in want["interventions"]]
        np.testing.assert_array_equal(got["user_rates"], want["user_rates"])
        assert got["fairness"] == want["fairness"] and got["eta"] == want["eta"]
        assert got["assignment_mask"].shape == (n, k + 1) and got["assignment_mask"].dtype == bool
        np.testing.assert_array_equal(
            got["assignment_mask"], np.array(want["action_mask"]["assignment"], bool)
        )
    assert shapes["uav_energy_j"][0] == (m,)


def test_the_nested_infos_are_named_in_the_error_for_an_unknown_layout():
    with pytest.raises(ValueError, match="infos must be one of"):
        swarmrl.parallel_env(infos="tensordict")


@pytest.mark.parametrize(
    "scenario, use_mask", [(None, False), (None, True), ("deploy/scale/m10.toml", False)]
)
def test_torchrl_wraps_the_env_and_its_specs_check(scenario, use_mask):
    config = None if scenario is None else REPO / scenario
    env = PettingZooWrapper(
        env=swarmrl.parallel_env(config, infos="flat"), return_state=False, use_mask=use_mask, seed=0
    )
    check_env_specs(env, seed=0)
    m = env._env.num_uavs
    assert env.group_map == {"uav": [f"uav_{i}" for i in range(m)]}
    td = env.rollout(4)
    # Random actions from TorchRL's specs break eq. 33 and the budget; the env repairs them.
    assert td["next", "uav", "info", "assignment_mask"].shape[-3:-2] == (m,)
    assert td["next", "uav", "info", "repairs_power_scaled"].sum() > 0
    assert torch.isfinite(td["next", "uav", "reward"]).all()
    if use_mask:
        assert td["next", "uav", "mask"].all()  # no agent leaves an episode early


def _run_example(*args):
    sys.path.insert(0, str(REPO / "python/examples"))
    try:
        import torchrl_mappo
    finally:
        sys.path.pop(0)
    out = io.StringIO()
    log = torchrl_mappo.train(torchrl_mappo.parse_args(list(args)), out=out)
    return log, out.getvalue()


def test_the_torchrl_example_trains_a_few_iterations_and_evaluates(tmp_path):
    algo = "ippo"  # (MAPPO in the next test)
    log, printed = _run_example(
        "--algo", algo, "--iterations", "2", "--frames-per-batch", "120",
        "--minibatch-size", "60", "--epochs", "2", "--hidden", "32",
        "--config", str(REPO / "deploy/default.toml"),
        "--log", str(tmp_path / "log.csv"), "--save", str(tmp_path / "policy.pt"),
        "--eval-episodes", "3", "--eval-seed", "5", "--eval-out", str(tmp_path / "eval.json"),
        "--eval-every", "2", "--eval-during-episodes", "2",
    )
    # The evaluation during training after iteration 2 only; its time is not training time.
    assert np.isnan(log[0]["eval_return"]) and np.isfinite(log[1]["eval_return"])
    assert log[0]["eval_s"] == 0 and log[1]["eval_s"] > 0
    assert log[1]["train_s"] <= log[1]["wall_s"] - log[1]["eval_s"] + 0.02
    summary = json.loads((tmp_path / "eval.json").read_text())
    assert summary["policy"] == "torchrl-ippo" and summary["episodes"] == 3
    assert summary["seed"] == 5 and len(summary["per_episode_return"]) == 3
    assert summary["metrics"]["return"]["mean"] == pytest.approx(
        np.mean(summary["per_episode_return"]))
    assert "evaluation over 3 episodes of seed 5" in printed
    assert [row["iteration"] for row in log] == [1, 2]
    assert [row["frames"] for row in log] == [120, 240]
    # 120 frames are two whole 60-slot episodes: each batch ends two episodes.
    assert [row["episodes"] for row in log] == [2, 2]
    assert all(np.isfinite(row["mean_return"]) and row["mean_return"] > 0 for row in log)
    assert f"{algo} iteration 2" in printed
    assert (tmp_path / "log.csv").read_text().count("\n") == 3
    state = torch.load(tmp_path / "policy.pt")
    assert state and all(torch.isfinite(t).all() for t in state.values())


def test_the_example_is_reproducible_and_its_updates_change_the_policy(tmp_path):
    small = ["--algo", "mappo", "--iterations", "1", "--frames-per-batch", "60",
             "--minibatch-size", "30", "--hidden", "32"]
    runs = {}
    for name, epochs in (("a", "1"), ("b", "1"), ("frozen", "0")):
        log, _ = _run_example(*small, "--epochs", epochs, "--save", str(tmp_path / name))
        runs[name] = ([r["mean_return"] for r in log], torch.load(tmp_path / name))
    # Same seed, same run: TorchRL, the networks and the env are all seeded.
    assert runs["a"][0] == runs["b"][0]
    assert all(torch.equal(runs["a"][1][key], runs["b"][1][key]) for key in runs["a"][1])
    # Without PPO steps the weights stay the initial ones, with them they move.
    assert any(not torch.equal(runs["a"][1][key], runs["frozen"][1][key]) for key in runs["a"][1])
