"""Save and load, for every registered algorithm: parameters, deterministic predict, learning on; foreign zips refused."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

from sb3_ma2dbt import MA2DBT, registry

#: The block each member of the MA2DBT family builds (MA2DBT's default, then the presets').
TRANSFORMER_BLOCKS = {"ma2dbt": "delight", "ma2dt": "delight", "ma2t": "vanilla", "mat": "vanilla"}


def _class_path(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


def _check_algorithm_specific(name: str, model: Any, loaded: Any) -> None:
    """What only one algorithm saves, restored by its ``load``."""
    if isinstance(model, MA2DBT):  # the policy's options come back with it
        assert loaded.policy.block == model.policy.block == TRANSFORMER_BLOCKS[name]
        assert loaded.policy.d_model == model.policy.d_model == 16
    if name == "mappo":  # the value normaliser's running statistics are buffers of the policy
        assert float(loaded.policy.value_norm.running_mean) == float(model.policy.value_norm.running_mean) != 0.0
    if name == "maddpg":
        assert any(k.startswith("actors_target") for k in loaded.policy.state_dict())
        assert loaded.policy.critic_optimizer.state_dict()["state"]  # the optimizers' moments were saved
    if name == "ippo":  # loaded with an env id: SuperSuit's VecEnv is rebuilt with the saved copies (default: 4)
        assert loaded.n_copies == model.n_copies == registry.ALGORITHMS["ippo"].n_envs != 4
        assert loaded.env.num_envs == model.env.num_envs == loaded.n_copies * 2  # copies × agents


def test_save_load_predict_and_continue(algorithm, make_model, make_env, rollout_steps, tmp_path):
    model = make_model(algorithm.name)
    budget = 2 * rollout_steps(model)
    model.learn(budget)
    if algorithm.name == "mappo":
        assert float(model.policy.value_norm.count) > 1  # the statistics moved
    model.save(tmp_path / "m.zip")
    loaded = algorithm.load().load(tmp_path / "m.zip", env=make_env(algorithm), device="cpu")
    assert type(loaded) is type(model)
    for (name, p), (_, q) in zip(model.policy.state_dict().items(), loaded.policy.state_dict().items(), strict=True):
        assert th.equal(p, q), name
    _check_algorithm_specific(algorithm.name, model, loaded)
    model.observation_space.seed(0)
    obs = np.stack([model.observation_space.sample() for _ in range(8)])
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    loaded.learn(budget, reset_num_timesteps=False)
    assert loaded.num_timesteps == 2 * budget


@pytest.fixture(scope="module")
def zips(tmp_path_factory, make_model) -> dict[str, Path]:
    """A zip saved by each registered algorithm (untrained), and one by SB3's PPO (``"ppo"``)."""
    folder = tmp_path_factory.mktemp("zips")
    paths = {"ppo": folder / "ppo.zip"}
    PPO("MlpPolicy", "CartPole-v1", n_steps=16, batch_size=16, device="cpu").save(paths["ppo"])
    for name in registry.ALGORITHMS:
        paths[name] = folder / f"{name}.zip"
        make_model(name).save(paths[name])
    return paths


def test_loading_another_algorithms_zip_is_refused(algorithm, zips):
    """Each algorithm refuses SB3's PPO zip and every other algorithm's, subclasses included (the presets are
    subclasses of MA2DBT, IPPO of PPO); a subclass of the algorithm refuses the algorithm's own zip."""
    cls = algorithm.load()
    expected = re.escape(_class_path(cls))
    with pytest.raises(ValueError, match=rf"saved by another algorithm .*, not by {expected}"):
        cls.load(zips["ppo"])
    for other in registry.ALGORITHMS:
        if other != algorithm.name:
            saved = re.escape(_class_path(registry.ALGORITHMS[other].load()))
            with pytest.raises(ValueError, match=rf"saved by {saved}, not by {expected}"):
                cls.load(zips[other])

    class Other(cls):  # type: ignore[misc, valid-type]
        pass

    with pytest.raises(ValueError, match=rf"saved by {expected}, not by {re.escape(_class_path(Other))}"):
        Other.load(zips[algorithm.name])
