"""swarmrl: the UAV-swarm environment of MAHPPO-AM from Python, at Rust speed.

The environment is the Rust crate ``swarm-env`` (the paper's system model, SPEC §1–6, checked
against independent golden values), reached through ``swarmrl._core``. This module gives it
the faces Python RL code expects:

* :func:`parallel_env` — a PettingZoo ``ParallelEnv``: agents ``uav_0 … uav_{M-1}``, each with
  the global observation and a hybrid ``Dict`` action in physical units;
* :class:`VecEnv` — a Gymnasium ``VectorEnv`` of E environments stepped in one call, with
  batched NumPy arrays in and out and no per-env Python loop;
* :class:`Policy` and :func:`evaluate` — the Rust random and heuristic references;
* the model's formulas (:func:`los_probability`, :func:`user_rates`, ...), for checks.

Configuration: ``config`` is None (the paper's Table 1), a dict of ``[env]`` fields, or a path
to a TOML file (a run file's ``[env]`` table, or env fields at top level); keyword arguments
override single fields. Every value is checked by the Rust code; a bad one raises
``ValueError`` naming the field, as the Rust binaries do.

Actions: ``assignment`` holds, per subcarrier, a GU index ``0..K-1`` or ``K`` for idle (the
``MultiDiscrete([K+1]*N)`` option; ``-1`` is accepted too); ``power_w`` the power per
subcarrier (W, sum ≤ p_max); ``speed_mps``, ``azimuth_rad`` ∈ [0, 2π) and ``polar_rad`` ∈
[π/3, 2π/3] the motion command. A GU may be served by one (UAV, subcarrier) per slot (eq. 33):
sample assignments with :func:`sample_assignment` or :meth:`SwarmParallelEnv.sample_actions`.
By default (``invalid_actions="repair"``) every action the env's own ``action_space`` can
sample is accepted, so ``{a: env.action_space(a).sample() for a in env.agents}`` steps: a GU
already taken earlier in (UAV, subcarrier) index order becomes idle (eq. 33: the first keeps
it), a power vector over p_max is scaled onto it, an azimuth is wrapped into [0, 2π) and a
polar angle clipped into [π/3, 2π/3], each counted in ``info["repairs"]``; speeds over v_max
the environment clips itself (``info["interventions"]``). What no rule repairs (NaN, a
negative power, a GU index out of range, a wrong shape) raises ``ValueError``. Strict mode,
``invalid_actions="raise"``, raises on every invalid action, naming the agent and
subcarrier, and changes nothing.

Infos: nested by default (``info["repairs"]`` a dict, ``info["interventions"]`` one dict per
UAV, ``info["action_mask"]`` in ``Dict.sample(mask=...)`` form); ``infos="flat"`` gives fixed-
shape arrays only, as TorchRL's ``PettingZooWrapper`` needs (python/examples/torchrl_mappo.py).
"""

from __future__ import annotations

import math
import os
from typing import Any, Mapping, Optional, Union

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv as _GymVectorEnv
from gymnasium.vector.utils import batch_space
from pettingzoo import ParallelEnv

from . import _core
from ._core import (
    Policy,
    jain_index,
    los_probability,
    mean_path_loss_db,
    path_losses_db,
    propulsion_energy_j,
    resolve_config,
    user_rates,
)

__all__ = [
    "SwarmParallelEnv",
    "VecEnv",
    "Policy",
    "parallel_env",
    "evaluate",
    "resolve_config",
    "sample_assignment",
    "assignment_mask",
    "los_probability",
    "path_losses_db",
    "mean_path_loss_db",
    "user_rates",
    "jain_index",
    "propulsion_energy_j",
]

Config = Union[None, Mapping[str, Any], str, "os.PathLike[str]"]

_ACTION_KEYS = ("assignment", "power_w", "speed_mps", "azimuth_rad", "polar_rad")


def _check_seed(seed: Any, name: str = "seed") -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2**64:
        raise ValueError(f"{name} must be an int in [0, 2**64), got {seed!r}")
    return int(seed)


def evaluate(
    policy: Any,
    episodes: int = 100,
    seed: int = 0,
    config: Config = None,
    *,
    invalid_actions: str = "repair",
    **overrides: Any,
) -> dict:
    """Runs ``policy`` for ``episodes`` episodes on the evaluation seeds of ``seed``, as the
    ``eval`` binary does: the same episodes for the same ``seed``, whatever the policy.

    ``policy`` is the name of a Rust policy (random, heuristic, heuristic-loiter,
    heuristic-fair[:MARGIN]; heuristic-fair turns the observation extras on), or a Python
    policy: a callable, or an object with ``act`` (and optionally ``reset(seed)``, called at
    the start of every episode), given the global observation (a float64 array of length D,
    every agent's observation) and returning the joint action either as the five arrays of
    :meth:`Policy.act` (assignment [M, N], power_w [M, N], speed_mps, azimuth_rad, polar_rad
    [M]) or as a PettingZoo action dict ``{"uav_0": {"assignment": ..., ...}, ...}``. Its
    invalid actions are repaired as :func:`parallel_env`'s are (``invalid_actions="repair"``,
    counted under ``"repairs"``) or refused (``"raise"``); an exception it raises stops the
    evaluation and is raised again.

    Returns ``{metric: {mean, std, min, max}}``, the per-episode metrics under ``"episodes"``,
    each episode's cumulative rate of every GU at its end under ``"final_rates"``, and
    ``"fairness_carried"``: ``{value, ci95_low, ci95_high, std_error, resamples}``, Jain's index over each
    GU's rate summed over all the episodes (the figure the paper's 0.98–0.99 compares with;
    its interval is ± 1.96 bootstrap standard errors over episodes, at most 1; compare it only
    at equal numbers of episodes, as it rises towards 1 as episodes are added)."""
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes must be an int ≥ 1, got {episodes!r}")
    if isinstance(policy, str):
        return _core.evaluate(policy, int(episodes), _check_seed(seed), config, **overrides)
    repair = _invalid_actions(invalid_actions)
    act = getattr(policy, "act", policy)
    if not callable(act):
        raise TypeError(
            "policy must be a Rust policy's name, a callable or an object with act(observation)"
        )
    reset = getattr(policy, "reset", None)
    c = resolve_config(config, **overrides)
    m, n = c["num_uavs"], c["num_subcarriers"]
    agents = [f"uav_{i}" for i in range(m)]
    # A dict action's arrays, filled every slot (the Rust side copies them at once).
    joint = (np.empty((m, n), np.int64), np.empty((m, n)), *(np.empty(m) for _ in range(3)))

    def arrays(observation: np.ndarray):
        out = act(observation)
        if isinstance(out, Mapping):
            missing = [a for a in agents if a not in out]
            if missing:
                raise ValueError(f"the policy's action dict lacks agents {missing}")
            _fill_joint_action(out, agents, joint)
            return joint
        if not isinstance(out, (tuple, list)) or len(out) != 5:
            raise TypeError(
                "the policy must return (assignment, power_w, speed_mps, azimuth_rad, "
                "polar_rad) or a PettingZoo action dict"
            )
        a, p, v, az, po = out
        return (
            np.ascontiguousarray(a, np.int64),
            *(np.ascontiguousarray(x, np.float64) for x in (p, v, az, po)),
        )

    return _core.evaluate_callable(
        arrays, reset, int(episodes), _check_seed(seed), repair, config, **overrides
    )


def _fill_joint_action(
    actions: Mapping[str, Mapping[str, Any]], agents: list, out: tuple
) -> None:
    """Checks each agent's PettingZoo action dict and writes it into the five arrays ``out``
    (assignment [M, N], power_w [M, N], speed_mps, azimuth_rad, polar_rad [M])."""
    n = out[0].shape[1]
    assignment, power, speed, azimuth, polar = out
    for m, agent in enumerate(agents):
        act = actions[agent]
        if not isinstance(act, Mapping):
            raise ValueError(f"{agent}: an action is a dict with keys {_ACTION_KEYS}")
        for key in _ACTION_KEYS:
            if key not in act:
                raise ValueError(f"{agent}: action key {key!r} is missing")
        unknown = set(act) - set(_ACTION_KEYS)
        if unknown:
            raise ValueError(f"{agent}: unknown action keys {sorted(unknown)}")
        a = np.asarray(act["assignment"])
        if a.shape != (n,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(
                f"{agent}: assignment must be {n} integers, got {a.dtype} shape {a.shape}"
            )
        p = np.asarray(act["power_w"], dtype=np.float64)
        if p.shape != (n,):
            raise ValueError(f"{agent}: power_w must have shape ({n},), got {p.shape}")
        assignment[m] = a
        power[m] = p
        for key, dest in (("speed_mps", speed), ("azimuth_rad", azimuth), ("polar_rad", polar)):
            v = np.asarray(act[key], dtype=np.float64).ravel()
            if v.shape != (1,):
                raise ValueError(f"{agent}: {key} must be one number, got shape {v.shape}")
            dest[m] = v[0]


def _invalid_actions(value: str) -> bool:
    if value not in ("raise", "repair"):
        raise ValueError(f'invalid_actions must be "raise" or "repair", got {value!r}')
    return value == "repair"


def assignment_mask(num_users: int, num_subcarriers: int, taken: Any = ()) -> np.ndarray:
    """The eq. 33 mask for one UAV's N subcarriers, given the GUs ``taken`` earlier in the slot.

    Returns int8 [N, K+1]: option k (a GU) is 1 if GU k is not in ``taken``; option K (idle) is
    always 1. Within the UAV, choices are sequential too: after subcarrier n takes GU k, GU k
    is masked for n+1 … (see :func:`sample_assignment`).
    """
    mask = np.ones((num_subcarriers, num_users + 1), dtype=np.int8)
    for k in np.asarray(list(taken), dtype=np.int64).ravel():
        if 0 <= k < num_users:
            mask[:, k] = 0
    return mask


def sample_assignment(
    rng: np.random.Generator,
    num_uavs: int,
    num_users: int,
    num_subcarriers: int,
    logits: Optional[np.ndarray] = None,
) -> np.ndarray:
    """Samples a joint assignment that satisfies eq. 33, as the Rust policies do.

    Sequentially over (UAV m, subcarrier n) in index order, each choice is drawn from the
    options still available (GUs not taken earlier in the slot, and idle = K): uniformly, or
    with probabilities softmax(``logits[m, n]``) over those options (``logits`` [M, N, K+1]).
    Returns int64 [M, N].
    """
    out = np.empty((num_uavs, num_subcarriers), dtype=np.int64)
    available = np.ones(num_users + 1, dtype=bool)
    for m in range(num_uavs):
        for n in range(num_subcarriers):
            options = np.flatnonzero(available)
            if logits is None:
                choice = int(rng.choice(options))
            else:
                z = np.asarray(logits[m, n], dtype=np.float64)[options]
                p = np.exp(z - z.max())
                choice = int(rng.choice(options, p=p / p.sum()))
            out[m, n] = choice
            if choice < num_users:
                available[choice] = False
    return out


def _observation_space(s: Mapping[str, Any]) -> spaces.Box:
    """The global observation's space: every entry's bounds (SPEC §6) from the Rust env."""
    return spaces.Box(
        np.asarray(s["observation_low"], np.float64),
        np.asarray(s["observation_high"], np.float64),
        dtype=np.float64,
    )


_INFOS = ("nested", "flat")


def _check_infos(value: str) -> bool:
    if value not in _INFOS:
        raise ValueError(f"infos must be one of {_INFOS}, got {value!r}")
    return value == "flat"


def _flat_info(info: Mapping[str, Any], assignment_mask: np.ndarray) -> dict[str, np.ndarray]:
    """The slot's info as fixed-shape arrays only (what TorchRL's PettingZooWrapper turns into
    specs): the nested ``repairs`` counts and per-UAV ``interventions`` become one entry per
    count, and the mask becomes ``assignment_mask`` (N, K+1) — not ``action_mask``, which
    TorchRL takes as the mask of the whole action and cannot apply to a Dict action."""
    out: dict[str, np.ndarray] = {}
    for key, value in info.items():
        if key == "action_mask":
            continue
        if key == "repairs":
            for name, count in value.items():
                out[f"repairs_{name}"] = np.asarray(count, np.int64)
        elif key == "interventions":
            for name in value[0]:
                out[f"interventions_{name}"] = np.array([u[name] for u in value], np.int64)
        else:
            out[key] = np.asarray(value)
    out["assignment_mask"] = assignment_mask
    return out


def _agent_action_space(s: Mapping[str, Any]) -> spaces.Dict:
    k, n = s["num_users"], s["num_subcarriers"]
    return spaces.Dict(
        {
            "assignment": spaces.MultiDiscrete([k + 1] * n),
            "power_w": spaces.Box(0.0, s["p_max_w"], (n,), np.float64),
            "speed_mps": spaces.Box(0.0, s["v_max_mps"], (1,), np.float64),
            "azimuth_rad": spaces.Box(0.0, 2.0 * math.pi, (1,), np.float64),
            "polar_rad": spaces.Box(math.pi / 3.0, 2.0 * math.pi / 3.0, (1,), np.float64),
        }
    )


class SwarmParallelEnv(ParallelEnv):
    """The scenario as a PettingZoo ``ParallelEnv`` (see the module's docs).

    Every agent observes the global state (SPEC §6 layout, length D) and gets the shared
    reward η(t) (times ``reward_scale``). T slots make an episode and T is a time limit, so
    the last step sets ``truncations`` (never ``terminations``). ``infos[agent]`` holds the
    slot's rates, fairness, energy, η, interventions and repairs, and ``action_mask``: the
    per-subspace masks of ``Dict.sample(mask=...)``, the eq. 33 mask at the start of the slot
    (the constraint couples agents; :meth:`sample_actions` samples a valid joint action).

    ``infos="flat"`` gives every info entry as a fixed-shape NumPy array instead (what TorchRL's
    ``PettingZooWrapper`` needs): ``repairs_<count>``, ``interventions_<count>`` (one per UAV),
    the scalars and arrays as they are, and ``assignment_mask`` (N, K+1), True where a GU (or
    idle, the last column) may be chosen at the start of the slot.
    """

    metadata = {"name": "swarmrl_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        config: Config = None,
        *,
        invalid_actions: str = "repair",
        infos: str = "nested",
        **overrides: Any,
    ):
        repair = _invalid_actions(invalid_actions)
        self._flat_infos = _check_infos(infos)
        self._env = _core.Env(config, overrides, repair=repair)
        s = self._env.scenario()
        self.scenario = s
        self.num_uavs, self.num_users = s["num_uavs"], s["num_users"]
        self.num_subcarriers = s["num_subcarriers"]
        self.possible_agents = [f"uav_{m}" for m in range(self.num_uavs)]
        self.agents: list[str] = []
        self.observation_spaces = {a: _observation_space(s) for a in self.possible_agents}
        self.action_spaces = {a: _agent_action_space(s) for a in self.possible_agents}
        m, n = self.num_uavs, self.num_subcarriers
        self._assignment = np.empty((m, n), np.int64)
        self._power = np.empty((m, n), np.float64)
        self._speed = np.empty(m, np.float64)
        self._azimuth = np.empty(m, np.float64)
        self._polar = np.empty(m, np.float64)
        self._rng = np.random.default_rng()
        self._mask = {
            "assignment": tuple(np.ones(self.num_users + 1, np.int8) for _ in range(n)),
            "power_w": None,
            "speed_mps": None,
            "azimuth_rad": None,
            "polar_rad": None,
        }
        self._assignment_mask = np.array(self._mask["assignment"], bool)  # (infos="flat")

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Dict:
        return self.action_spaces[agent]

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts an episode. ``seed`` fixes this episode and, through it, the seeds of the
        following resets without a seed; the same seed gives the same episode."""
        if seed is not None:
            env_seed = _check_seed(seed)
            self._rng = np.random.default_rng(env_seed)
        else:
            env_seed = int(self._rng.integers(0, 2**63))
        self._env.reset(env_seed)
        self.agents = list(self.possible_agents)
        obs = np.array(self._env.observation())
        if self._flat_infos:
            # The same entries as a step's (TorchRL makes its info specs from the reset's).
            info = _flat_info(self._env.info(), self._assignment_mask)
        else:
            info = {"action_mask": self._mask}
        return {a: obs for a in self.agents}, {a: info for a in self.agents}

    def step(self, actions: Mapping[str, Mapping[str, Any]]):
        if not self.agents:
            raise ValueError("the episode is over; call reset()")
        missing = [a for a in self.agents if a not in actions]
        extra = [a for a in actions if a not in self.agents]
        if missing or extra:
            raise ValueError(
                f"actions must hold exactly the live agents: missing {missing}, unknown {extra}"
            )
        _fill_joint_action(
            actions,
            self.agents,
            (self._assignment, self._power, self._speed, self._azimuth, self._polar),
        )
        reward, done = self._env.step(
            self._assignment, self._power, self._speed, self._azimuth, self._polar
        )
        info = self._env.info()
        if self._flat_infos:
            info = _flat_info(info, self._assignment_mask)
        else:
            info["action_mask"] = self._mask
        obs = np.array(self._env.observation())
        agents = self.agents
        result = (
            {a: obs for a in agents},
            {a: float(reward) for a in agents},
            {a: False for a in agents},
            {a: bool(done) for a in agents},
            {a: info for a in agents},
        )
        if done:
            self.agents = []
        return result

    def sample_actions(self, rng: Optional[np.random.Generator] = None) -> dict[str, dict]:
        """A valid random joint action (eq. 33 assignment, power within the budget)."""
        rng = self._rng if rng is None else rng
        s = self.scenario
        assignment = sample_assignment(rng, self.num_uavs, self.num_users, self.num_subcarriers)
        out = {}
        for m, agent in enumerate(self.possible_agents):
            share = rng.dirichlet(np.ones(self.num_subcarriers + 1))[: self.num_subcarriers]
            out[agent] = {
                "assignment": assignment[m],
                "power_w": share * s["p_max_w"],
                "speed_mps": rng.uniform(0.0, s["v_max_mps"], 1),
                "azimuth_rad": rng.uniform(0.0, 2.0 * math.pi, 1),
                "polar_rad": rng.uniform(math.pi / 3.0, 2.0 * math.pi / 3.0, 1),
            }
        return out

    def state(self) -> np.ndarray:
        """The global state (every agent's observation)."""
        return np.array(self._env.observation())

    def episode_metrics(self) -> dict:
        """The current episode's metrics (return, fairness, energy, ...)."""
        return self._env.episode_metrics()

    def render(self):
        return None

    def close(self):
        pass


def parallel_env(
    config: Config = None,
    *,
    invalid_actions: str = "repair",
    infos: str = "nested",
    **overrides: Any,
) -> SwarmParallelEnv:
    """The scenario as a PettingZoo ``ParallelEnv`` (see :class:`SwarmParallelEnv`)."""
    return SwarmParallelEnv(config, invalid_actions=invalid_actions, infos=infos, **overrides)


class VecEnv(_GymVectorEnv):
    """E environments stepped together in Rust: a Gymnasium ``VectorEnv``.

    ``step(actions)`` takes the batched joint action as a dict of arrays — ``assignment``
    int [E, M, N], ``power_w`` [E, M, N], ``speed_mps``, ``azimuth_rad``, ``polar_rad``
    [E, M] — and returns ``(obs [E, D], rewards [E], terminations [E], truncations [E],
    infos)``. ``obs``, ``rewards`` and ``truncations`` are read-only views of the Rust
    buffers, overwritten by the next step (copy what you keep): no observation is copied.

    Autoreset: ``AutoresetMode.SAME_STEP``. An env whose episode ends (always by the time
    limit T: ``truncations``) is reset within the same step, so ``obs`` shows its next
    episode's first observation; its last observation is ``infos["final_obs"][i]`` (where
    ``infos["_final_obs"][i]``) and its episode metrics ``infos["final_info"][i]``. Episode
    seeds derive from ``seed`` (as in the Rust trainer's shards); ``reset(seed=s)`` restarts
    every env on the seed stream of ``s``.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        num_envs: int,
        config: Config = None,
        *,
        seed: int = 0,
        invalid_actions: str = "repair",
        **overrides: Any,
    ):
        repair = _invalid_actions(invalid_actions)
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an int ≥ 1, got {num_envs!r}")
        self._config, self._overrides, self._repair = config, overrides, repair
        self._core = _core.VecEnv(
            int(num_envs), config, overrides, seed=_check_seed(seed), repair=repair
        )
        s = self._core.scenario()
        self.scenario = s
        self.num_envs = int(num_envs)
        m, k, n = s["num_uavs"], s["num_users"], s["num_subcarriers"]
        self.single_observation_space = _observation_space(s)
        self.single_action_space = spaces.Dict(
            {
                "assignment": spaces.MultiDiscrete(np.full((m, n), k + 1)),
                "power_w": spaces.Box(0.0, s["p_max_w"], (m, n), np.float64),
                "speed_mps": spaces.Box(0.0, s["v_max_mps"], (m,), np.float64),
                "azimuth_rad": spaces.Box(0.0, 2.0 * math.pi, (m,), np.float64),
                "polar_rad": spaces.Box(math.pi / 3.0, 2.0 * math.pi / 3.0, (m,), np.float64),
            }
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._seed_rng = np.random.default_rng(int(seed))
        self._fresh = True
        self._bind()

    def _bind(self) -> None:
        self._obs = self._core.observations()
        self._final_obs = self._core.final_observations()
        self._rewards = self._core.rewards()
        self._dones = self._core.dones()
        self._terminations = np.zeros(self.num_envs, dtype=bool)
        self._terminations.setflags(write=False)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Restarts every env at slot 0: with ``seed``, on that seed stream; without, on the
        next stream drawn from the constructor's seed (the first reset after construction
        keeps the constructor's stream). The same seeds give the same episodes."""
        if seed is not None:
            self._new_core(_check_seed(seed))
        elif not self._fresh:
            self._new_core(int(self._seed_rng.integers(0, 2**63)))
        self._fresh = False
        return self._obs, {}

    def _new_core(self, seed: int) -> None:
        self._core = _core.VecEnv(
            self.num_envs, self._config, self._overrides, seed=seed, repair=self._repair
        )
        self._bind()

    def step(self, actions: Mapping[str, Any]):
        try:
            arrays = [actions[k] for k in _ACTION_KEYS]
        except (KeyError, TypeError):
            raise ValueError(f"actions must be a dict with keys {_ACTION_KEYS}") from None
        a = np.ascontiguousarray(arrays[0], dtype=np.int64)
        rest = [np.ascontiguousarray(x, dtype=np.float64) for x in arrays[1:]]
        finished = self._core.step(a, *rest)
        self._fresh = False
        infos: dict[str, Any] = {}
        if finished:
            mask = np.zeros(self.num_envs, dtype=bool)
            final_info = np.full(self.num_envs, None, dtype=object)
            for index, episode, seed, metrics in finished:
                mask[index] = True
                final_info[index] = dict(metrics, episode=episode, seed=seed)
            infos = {
                "final_obs": self._final_obs,
                "_final_obs": mask,
                "final_info": final_info,
                "_final_info": mask,
            }
        return self._obs, self._rewards, self._terminations, self._dones, infos

    def info(self, index: int) -> dict:
        """What happened in env ``index``'s last slot (rates, fairness, energy, ...)."""
        return self._core.info(index)

    def episodes(self) -> list[int]:
        """Episodes finished so far by each env."""
        return self._core.episodes()

    def close_extras(self, **kwargs: Any) -> None:
        pass
