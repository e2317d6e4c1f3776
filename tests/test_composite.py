"""The k-step composite-action wrapper: spaces, digit order, open-loop execution, reward sums, early stop,
``executed_steps``, agents leaving, action masks, bad input, and the registered gymnasium ids."""

from __future__ import annotations

import warnings
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

import envs  # noqa: F401  (registers the gymnasium ids)
from envs import cleaner, empty_goal, fire_fighter, go_together
from envs.composite import CompositeActionWrapper, decode_product, encode_product
from tests.dummy_envs import DyingEnv
from tests.test_toy_envs import OPTIMAL_PATH

ENV_MODULES: list[ModuleType] = [cleaner, fire_fighter, go_together, empty_goal]
MODULE_IDS = [module.__name__.split(".")[-1] for module in ENV_MODULES]
ENV_IDS = ["Cleaner-v0", "FireFighter-v0", "GoTogether-v0", "EmptyGoal-v0"]


@pytest.mark.parametrize("composite", ["split", "product"])
@pytest.mark.parametrize("module", ENV_MODULES, ids=MODULE_IDS)
def test_wrapped_env_passes_pettingzoo_tests(module: ModuleType, composite: str) -> None:
    def make() -> CompositeActionWrapper:
        return CompositeActionWrapper(module.parallel_env(), steps_per_decision=3, composite=composite, discount=0.9)

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(make(), num_cycles=400)
    parallel_seed_test(make)
    env = make()
    env.reset(seed=0)
    assert env.state_space.contains(env.state())
    assert env.unwrapped is env.env and str(env).endswith(f"<{composite} k=3>")


@pytest.mark.parametrize("module", ENV_MODULES, ids=MODULE_IDS)
def test_action_spaces(module: ModuleType) -> None:
    base = module.parallel_env()
    n = base.action_space(base.possible_agents[0]).n
    split = CompositeActionWrapper(base, steps_per_decision=4)
    product = CompositeActionWrapper(module.parallel_env(), steps_per_decision=4, composite="product")
    for agent in base.possible_agents:
        assert split.action_space(agent) == spaces.MultiDiscrete([n] * 4)
        assert split.action_space(agent) is split.action_space(agent)
        assert product.action_space(agent) == spaces.Discrete(n**4)
        assert split.observation_space(agent) is base.observation_space(agent)
    if module is empty_goal:
        assert product.action_space("player_0").n == 130_321, "19^4 options for football at k = 4"


def test_product_digits_first_primitive_most_significant() -> None:
    assert encode_product([1, 0, 0], 4) == 16 and encode_product([0, 0, 1], 4) == 1
    assert decode_product(16, 4, 3) == [1, 0, 0] and decode_product(1, 4, 3) == [0, 0, 1]
    assert encode_product([2, 3], 4) == 2 * 4 + 3
    assert decode_product(19**4 - 1, 19, 4) == [18, 18, 18, 18]
    for code in range(4**3):
        assert encode_product(decode_product(code, 4, 3), 4) == code
    with pytest.raises(ValueError):
        decode_product(64, 4, 3)
    with pytest.raises(ValueError):
        encode_product([4], 4)


def test_product_digit_order_drives_the_env() -> None:
    """agent_1 starts on the bottom row: "down, up" bumps the wall then climbs; "up, down" ends where it began."""
    env = CompositeActionWrapper(go_together.parallel_env(), steps_per_decision=2, composite="product")
    env.reset(seed=0)
    down_then_up = encode_product([1, 0], 4)
    assert down_then_up == 4
    _, _, _, _, infos = env.step({"agent_0": encode_product([3, 0], 4), "agent_1": down_then_up})
    assert env.unwrapped.positions == [(11, 2), (12, 2)] and infos["agent_1"]["executed_steps"] == 2
    env.reset(seed=0)
    env.step({"agent_0": 0, "agent_1": encode_product([0, 1], 4)})  # agent_0: up, up (code 0)
    assert env.unwrapped.positions == [(10, 1), (13, 2)]


@pytest.mark.parametrize("composite", ["split", "product"])
@pytest.mark.parametrize("module", ENV_MODULES, ids=MODULE_IDS)
def test_open_loop_execution_equals_stepping_the_base_env(module: ModuleType, composite: str) -> None:
    """Same seed, same primitives: the wrapper returns exactly what k base steps return, rewards discounted."""
    k, discount = 3, 0.9
    wrapped = CompositeActionWrapper(module.parallel_env(), steps_per_decision=k, composite=composite, discount=discount)
    base = module.parallel_env()
    obs_w, _ = wrapped.reset(seed=11)
    obs_b, _ = base.reset(seed=11)
    rng = np.random.default_rng(11)
    n = base.action_space(base.possible_agents[0]).n
    decisions = 0
    while wrapped.agents and decisions < 40:
        plans = {agent: rng.integers(n, size=k) for agent in wrapped.agents}
        actions = {a: (p if composite == "split" else encode_product(p, n)) for a, p in plans.items()}
        obs_w, rew_w, term_w, trunc_w, info_w = wrapped.step(actions)
        expected = dict.fromkeys(plans, 0.0)
        for i in range(k):
            obs_b, rew_b, term_b, trunc_b, _ = base.step({a: int(p[i]) for a, p in plans.items()})
            for agent, reward in rew_b.items():
                expected[agent] += discount**i * reward
            if any(term_b.values()) or any(trunc_b.values()):
                break
        assert {a: info["executed_steps"] for a, info in info_w.items()} == dict.fromkeys(plans, i + 1)
        assert rew_w == pytest.approx(expected) and term_w == term_b and trunc_w == trunc_b
        for agent in obs_b:
            np.testing.assert_array_equal(obs_w[agent], obs_b[agent])
        np.testing.assert_array_equal(wrapped.state(), base.state())
        assert wrapped.agents == base.agents
        decisions += 1


def test_early_stop_at_termination_and_truncation() -> None:
    # The 23-step optimum with k = 5: four full chunks, then a chunk that stops after 3 steps on the goal.
    env = CompositeActionWrapper(go_together.parallel_env(), steps_per_decision=5)
    env.reset(seed=0)
    path = [*OPTIMAL_PATH, (0, 0), (0, 0)]  # two extra primitives that must never run
    total, executed = 0.0, []
    for start in range(0, 25, 5):
        chunk = path[start : start + 5]
        _, rewards, terminations, truncations, infos = env.step(
            {"agent_0": [a for a, _ in chunk], "agent_1": [b for _, b in chunk]}
        )
        total += rewards["agent_0"]
        executed.append(infos["agent_0"]["executed_steps"])
    assert executed == [5, 5, 5, 5, 3] and total == 9.5 and all(terminations.values()) and not any(truncations.values())
    assert env.agents == [] and env.unwrapped.num_steps == 23
    # A horizon of 7 with k = 3: chunks of 3, 3, then 1 step that is truncated.
    env = CompositeActionWrapper(fire_fighter.parallel_env(max_cycles=7), steps_per_decision=3, composite="product")
    env.reset(seed=0)
    executed = []
    while env.agents:
        _, _, terminations, truncations, infos = env.step({agent: 5 for agent in env.agents})
        executed.append(infos["fighter_0"]["executed_steps"])
    assert executed == [3, 3, 1] and all(truncations.values()) and not any(terminations.values())


@pytest.mark.parametrize(("discount", "expected"), [(1.0, -1.0), (0.5, -0.375), (0.0, 0.0)])
def test_discounted_sum_of_chunk_rewards(discount: float, expected: float) -> None:
    """agent_0 climbs 3 cells while agent_1 bumps the bottom wall: squared distances 5, 10, 17 -> 0, -0.5, -0.5."""
    env = CompositeActionWrapper(go_together.parallel_env(), steps_per_decision=3, discount=discount)
    env.reset(seed=0)
    _, rewards, _, _, infos = env.step({"agent_0": [0, 0, 0], "agent_1": [1, 1, 1]})
    assert env.unwrapped.positions == [(9, 1), (13, 2)]
    assert rewards == {"agent_0": expected, "agent_1": expected} and infos["agent_0"]["executed_steps"] == 3


def test_chunk_rewards_stop_with_the_first_departure() -> None:
    base = DyingEnv(n_agents=3, nvec=(2,))  # agent i earns i + 1 per step and leaves after i + 1 steps
    env = CompositeActionWrapper(base, steps_per_decision=4, discount=0.5)
    env.reset()
    rewards_seen = []
    while env.agents:
        _, rewards, _, _, _ = env.step({agent: [0, 1, 0, 1] for agent in env.agents})
        rewards_seen.append(rewards)
    assert rewards_seen == [{"a0": 1.0, "a1": 2.0, "a2": 3.0}, {"a1": 2.0, "a2": 3.0}, {"a2": 3.0}]


def test_agents_that_left_stop_receiving_actions() -> None:
    """DyingEnv: agent i leaves after i + 1 steps; each departure ends the chunk, and the dead get no actions."""
    base = DyingEnv(n_agents=3, nvec=(3,))
    env = CompositeActionWrapper(base, steps_per_decision=3)
    env.reset()
    chunk = {agent: [2, 1, 0] for agent in env.possible_agents}
    executed = []
    while env.agents:
        _, _, terminations, _, infos = env.step(chunk)  # actions for every possible agent, dead ones included
        executed.append({agent: info["executed_steps"] for agent, info in infos.items()})
        assert any(terminations.values())
    assert executed == [{"a0": 1, "a1": 1, "a2": 1}, {"a1": 1, "a2": 1}, {"a2": 1}]
    assert [sorted(step) for step in base.received] == [["a0", "a1", "a2"], ["a1", "a2"], ["a2"]]
    assert all(action == 2 for step in base.received for action in step.values()), "each chunk restarts at sub-action 0"


class TruncatedDepartures(DyingEnv):
    """DyingEnv whose agents leave by truncation (a per-agent time limit) instead of termination."""

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        obs, rewards, terminations, truncations, infos = super().step(actions)
        return obs, rewards, truncations, terminations, infos


def test_a_single_agent_truncation_ends_the_chunk() -> None:
    base = TruncatedDepartures(n_agents=3, nvec=(2,))
    env = CompositeActionWrapper(base, steps_per_decision=3)
    env.reset()
    _, _, terminations, truncations, infos = env.step({agent: [1, 1, 1] for agent in env.agents})
    assert truncations == {"a0": True, "a1": False, "a2": False} and not any(terminations.values())
    assert infos["a1"]["executed_steps"] == 1 and env.agents == ["a1", "a2"] and len(base.received) == 1


@pytest.mark.parametrize("composite", ["split", "product"])
def test_action_masks_are_translated(composite: str) -> None:
    base = DyingEnv(n_agents=2, nvec=(3,), masks=True, horizon=5)  # option 0 of each primitive is invalid
    env = CompositeActionWrapper(base, steps_per_decision=2, composite=composite)
    _, infos = env.reset()
    mask = infos["a0"]["action_mask"]
    if composite == "split":  # Gymnasium's MultiDiscrete form: one int8 mask per sub-action
        assert isinstance(mask, tuple) and all(part.dtype == np.int8 for part in mask)
        assert [part.tolist() for part in mask] == [[0, 1, 1], [1, 1, 1]]
    else:
        assert mask.dtype == np.int8
        assert mask.tolist() == [int(decode_product(a, 3, 2)[0] != 0) for a in range(9)] == [0, 0, 0, 1, 1, 1, 1, 1, 1]
    for _ in range(20):  # Gymnasium samples with the mask: the first primitive is never the invalid option 0
        action = env.action_space("a0").sample(mask=mask)
        assert (action[0] if composite == "split" else decode_product(int(action), 3, 2)[0]) != 0
    _, _, _, _, infos = env.step({"a0": [1, 2] if composite == "split" else 5, "a1": [1, 2] if composite == "split" else 5})
    mask = infos["a1"]["action_mask"]
    assert infos["a1"]["executed_steps"] == 1 and (len(mask) == 2 if composite == "split" else mask.shape == (9,))


@pytest.mark.parametrize("composite", ["split", "product"])
def test_masked_composite_view_passes_the_parallel_api_test(composite: str) -> None:
    base = DyingEnv(n_agents=2, nvec=(3,), masks=True, horizon=6)
    parallel_api_test(CompositeActionWrapper(base, steps_per_decision=2, composite=composite), num_cycles=20)


def test_bad_arguments_raise() -> None:
    for k in (0, -1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="steps_per_decision"):
            CompositeActionWrapper(go_together.parallel_env(), steps_per_decision=k)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="composite"):
        CompositeActionWrapper(go_together.parallel_env(), steps_per_decision=2, composite="joint")
    for discount in (-0.1, 1.5):
        with pytest.raises(ValueError, match="discount"):
            CompositeActionWrapper(go_together.parallel_env(), steps_per_decision=2, discount=discount)
    inner = CompositeActionWrapper(go_together.parallel_env(), steps_per_decision=2)  # MultiDiscrete per agent
    with pytest.raises(ValueError, match="Discrete action space"):
        CompositeActionWrapper(inner, steps_per_decision=2)
    with pytest.raises(ValueError, match="Discrete action space"):
        CompositeActionWrapper(DyingEnv(n_agents=2, nvec=(3, 2)), steps_per_decision=2)


def test_bad_actions_raise() -> None:
    env = CompositeActionWrapper(go_together.parallel_env(), steps_per_decision=3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="3 sub-actions"):
        env.step({"agent_0": [0, 1], "agent_1": [0, 1, 2]})
    with pytest.raises(ValueError, match="outside"):
        env.step({"agent_0": [0, 1, 4], "agent_1": [0, 1, 2]})
    env = CompositeActionWrapper(go_together.parallel_env(), steps_per_decision=3, composite="product")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="outside"):
        env.step({"agent_0": 64, "agent_1": 0})
    with pytest.raises(ValueError, match="one integer"):
        env.step({"agent_0": [1, 2], "agent_1": 0})
    with pytest.raises(ValueError, match="No action"):
        env.step({})
    assert env.unwrapped.num_steps == 0, "a refused decision executes nothing"
    env.unwrapped.max_cycles = 1
    env.step({"agent_0": 0, "agent_1": 0})
    with pytest.raises(RuntimeError, match="reset"):
        env.step({"agent_0": 0, "agent_1": 0})


# ---------------------------------------------------------------------------------------------- gymnasium ids
@pytest.mark.parametrize(
    "kwargs",
    [{}, {"steps_per_decision": 3}, {"steps_per_decision": 2, "composite": "product"}],
    ids=["k1", "split3", "product2"],
)
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_registered_ids_build_team_views_that_pass_check_env(env_id: str, kwargs: dict[str, Any]) -> None:
    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    k = kwargs.get("steps_per_decision", 1)
    par_env = env.unwrapped.par_env
    n = par_env.unwrapped.action_space(par_env.possible_agents[0]).n
    per_agent = [n**k] if kwargs.get("composite") == "product" else [n] * k
    assert env.action_space.nvec.tolist() == per_agent * len(par_env.possible_agents)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(env.action_space.sample())
    assert isinstance(reward, float)
    assert info.get("executed_steps", 1) == k
    env.close()


def test_go_together_optimum_through_the_team_view() -> None:
    env = gym.make("GoTogether-v0", steps_per_decision=5)
    env.reset(seed=0)
    path = OPTIMAL_PATH + [(0, 0)] * 2
    total, terminated, decisions = 0.0, False, 0
    while not terminated:
        chunk = path[5 * decisions : 5 * decisions + 5]
        action = np.array([a for a, _ in chunk] + [b for _, b in chunk])
        _, reward, terminated, truncated, info = env.step(action)
        total += reward
        decisions += 1
        assert not truncated
    assert decisions == 5 and total == 9.5 and info["executed_steps"] == 3
