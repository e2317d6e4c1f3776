"""``policy_kwargs=dict(state_value=True)``: MA2DBT's values from the agent-specific global state, as MAPPO's critic.

Checked by hand where the code could fool itself: the values are the state network on ``[s, oⁱ, onehot(i)]`` written
out; each stored state belongs to its own observation (the dummy env's state is its step, which its observations
also carry); a time-limit end bootstraps from the *terminal* state (a value network that returns 10·s makes the
bootstrap γ·10·horizon, compared against the same rollout with a zero network); the value loss moves the state
network and not the encoder's value head; an env without a state falls back to the joint observation; the option
survives save/load; wrong combinations are refused with one clear error.
"""

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.env_util import make_vec_env
from torch import nn

from envs.escort import EscortVecEnv
from sb3_ma2dbt import MA2DBT, TeamEnv
from tests.dummy_envs import DyingEnv

HORIZON = 3


class _Stateless(DyingEnv):
    """The dummy env without a global state: the critic input falls back to the joint observation."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.state_space = None

    def state(self) -> np.ndarray:
        raise NotImplementedError


def _model(env_class=DyingEnv, value_norm: bool = False, **kwargs) -> MA2DBT:
    env = make_vec_env(lambda: TeamEnv(env_class(n_agents=3, horizon=HORIZON)), n_envs=2, seed=0)
    policy_kwargs = {"d_model": 16, "state_value": True, "value_norm": value_norm}
    return MA2DBT("MlpPolicy", env, n_steps=8, batch_size=16, n_epochs=1, seed=0, device="cpu", gamma=0.9,
                  policy_kwargs=policy_kwargs, **kwargs)  # fmt: skip


def _rollout(model: MA2DBT) -> None:
    _, callback = model._setup_learn(model.n_steps * model.n_envs)
    callback.on_training_start(locals(), globals())
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)


def test_values_are_the_state_network_by_hand():
    model = _model()
    policy = model.policy
    assert policy.state_dim == 1 and model.state_source == "state"
    obs = th.as_tensor(model.env.reset()).float()
    states = th.tensor([[0.0], [5.0]])
    with th.no_grad():
        by_hand = th.stack(
            [
                th.stack([policy.state_value_net(th.cat([states[b], obs[b, i], th.eye(3)[i]]))[0] for i in range(3)])
                for b in range(2)
            ]
        )
        th.testing.assert_close(policy.state_values(states, obs), by_hand)
    with pytest.raises(RuntimeError, match="state_value=True"):
        policy.predict_values(obs)


def test_stored_states_belong_to_their_observations_and_values_to_the_states():
    model = _model()
    _rollout(model)
    buf = model.rollout_buffer
    # DyingEnv: the state is the step t; agent 2 lives all HORIZON steps and observes [2, t].
    assert (buf.observations[:, :, 2, 0] == 2).all()
    assert sorted(np.unique(buf.states).tolist()) == list(range(HORIZON))  # every step of an episode occurs
    np.testing.assert_array_equal(buf.states[:, :, 0], buf.observations[:, :, 2, 1])
    with th.no_grad():
        obs = th.as_tensor(buf.observations.reshape(-1, 3, 2))
        values = model.policy.state_values(th.as_tensor(buf.states.reshape(-1, 1)), obs)
    np.testing.assert_allclose(buf.values.reshape(-1, 3), values.numpy(), atol=1e-6)


class _TenTimesState(nn.Module):
    """A value network that reads only the state: V = scale · s."""

    def __init__(self, scale: float) -> None:
        super().__init__()
        self.scale = scale

    def forward(self, x: th.Tensor) -> th.Tensor:
        return self.scale * x[..., :1]


def test_a_time_limit_end_bootstraps_from_the_terminal_state():
    rewards = {}
    for scale in (0.0, 10.0):
        model = _model()
        model.policy.state_value_net = _TenTimesState(scale)
        _rollout(model)
        rewards[scale] = model.rollout_buffer.rewards.copy()
    bootstrap = rewards[10.0] - rewards[0.0]  # (T, E, n): the value of the terminal state only where an episode ended
    ended = np.abs(bootstrap).sum(-1) > 0
    assert ended.sum() >= 2  # 8 steps of episodes of HORIZON steps in 2 envs
    np.testing.assert_allclose(bootstrap[ended], 0.9 * 10.0 * HORIZON, rtol=1e-6)  # s_T = HORIZON, not the reset's 0


def test_the_value_loss_trains_the_state_network_not_the_value_head():
    model = _model(value_norm=True)
    before = {name: p.detach().clone() for name, p in model.policy.named_parameters()}
    model.learn(32)
    moved = {name for name, p in model.policy.named_parameters() if not th.equal(p, before[name])}
    assert any(name.startswith("state_value_net.") for name in moved)
    assert any(name.startswith("encoder.") for name in moved)  # the actor still learns
    assert not any(name.startswith("value_head.") for name in moved)  # the encoder's values are not used


def test_an_env_without_state_gives_the_joint_observation():
    model = _model(env_class=_Stateless)
    assert model.state_source == "obs" and model.policy.state_dim == 6
    _rollout(model)
    buf = model.rollout_buffer
    np.testing.assert_array_equal(buf.states, buf.observations.reshape(*buf.states.shape))


def test_save_load_keeps_the_option_and_the_values(tmp_path):
    model = _model(value_norm=True)
    model.learn(16)
    model.save(tmp_path / "m.zip")
    loaded = MA2DBT.load(tmp_path / "m.zip", env=model.env, device="cpu")
    assert loaded.policy.state_value and loaded.policy.state_dim == 1 and loaded.state_source == "state"
    obs, states = th.as_tensor(model.env.reset()).float(), th.tensor([[1.0], [2.0]])
    with th.no_grad():
        th.testing.assert_close(loaded.policy.state_values(states, obs), model.policy.state_values(states, obs))
    loaded.learn(16)  # and it trains on


def test_wrong_combinations_are_refused():
    with pytest.raises(ValueError, match="state_value is for baseline='gae'"):
        _model(baseline="counterfactual")
    env = make_vec_env(lambda: TeamEnv(DyingEnv(n_agents=3, horizon=HORIZON)), n_envs=1)
    with pytest.raises(ValueError, match="choose one"):
        MA2DBT("MlpPolicy", env, n_steps=8, device="cpu", policy_kwargs={"state_value": True, "separate_value_encoder": True})


def test_the_escort_vec_env_is_asked_for_its_state():
    env = EscortVecEnv(2, seed=0, level="recon", max_cycles=20)
    model = MA2DBT("MlpPolicy", env, n_steps=16, batch_size=32, n_epochs=1, device="cpu", seed=0,
                   policy_kwargs={"d_model": 16, "state_value": True})  # fmt: skip
    assert all(env.get_attr("with_state"))
    assert model.policy.state_dim == int(np.prod(env.get_attr("state_space")[0].shape))
    model.learn(32)
    assert np.abs(model.rollout_buffer.states).sum() > 0
