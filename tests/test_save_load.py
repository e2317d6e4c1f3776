"""Save and load, for every registered algorithm: parameters, deterministic predict, learning on; foreign zips refused."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

from sb3_ma2dbt import MA2DBT, registry
from sb3_ma2dbt.common.save_util import SAVED_WITHOUT, save_policy_only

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


#: The optimizers an algorithm holds, where they are not just ``policy.optimizer``.
OPTIMIZERS = {"maddpg": {"policy.actor_optimizer", "policy.critic_optimizer"}}


def _zip_names(path: Path) -> set[str]:
    with zipfile.ZipFile(path) as archive:
        return set(archive.namelist())


def test_a_policy_only_zip_loads_predicts_as_saved_and_learns_on(algorithm, make_model, make_env, rollout_steps, tmp_path):
    """``save_policy_only`` drops exactly the optimizers' states; the class's ``load`` reads the zip, ``predict``
    acts as the saved model, ``learn`` goes on, and a full ``save`` of the loaded model loads with every state."""
    model = make_model(algorithm.name)
    budget = rollout_steps(model)
    model.learn(budget)
    if algorithm.name == "ippo":  # PPO's load: it would refuse the missing optimizer state
        with pytest.raises(TypeError, match="cannot read a policy-only zip"):
            save_policy_only(model, tmp_path / "slim.zip")
        return
    model.save(tmp_path / "full.zip")
    written = save_policy_only(model, tmp_path / "slim")
    assert written == tmp_path / "slim.zip"
    owners = {"policy": model.policy, "": model}
    optimizers = {
        f"{prefix}.{n}".lstrip(".")
        for prefix, owner in owners.items()
        for n, v in vars(owner).items()
        if isinstance(v, th.optim.Optimizer)
    }
    assert optimizers == OPTIMIZERS.get(algorithm.name, {"policy.optimizer"})
    optimizers = {f"{n}.pth" for n in optimizers}
    assert optimizers <= _zip_names(tmp_path / "full.zip")
    assert _zip_names(tmp_path / "slim.zip") == _zip_names(tmp_path / "full.zip") - optimizers
    assert written.stat().st_size < (tmp_path / "full.zip").stat().st_size
    loaded = algorithm.load().load(written, env=make_env(algorithm), device="cpu")
    assert not hasattr(loaded, SAVED_WITHOUT)  # forgotten: a later save is a full one
    for (name, p), (_, q) in zip(model.policy.state_dict().items(), loaded.policy.state_dict().items(), strict=True):
        assert th.equal(p, q), name
    for name in OPTIMIZERS.get(algorithm.name, {"policy.optimizer"}):  # fresh Adam moments
        owner, _, attribute = name.rpartition(".")
        assert not getattr(loaded.policy if owner else loaded, attribute).state_dict()["state"], name
    model.observation_space.seed(1)
    obs = np.stack([model.observation_space.sample() for _ in range(8)])
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    loaded.learn(budget)
    loaded.save(tmp_path / "again.zip")
    assert _zip_names(tmp_path / "again.zip") == _zip_names(tmp_path / "full.zip")
    algorithm.load().load(tmp_path / "again.zip", device="cpu")


def test_a_float16_policy_only_zip_rounds_the_parameters_and_keeps_the_buffers(make_model, rollout_steps, tmp_path):
    """MAPPO (its value normaliser's statistics are buffers): each loaded parameter is the saved one rounded to the
    nearest float16 (relative error ≤ 2^-11 inside float16's normal range), the buffers are exact."""
    model = make_model("mappo")
    model.learn(rollout_steps(model))
    loaded = type(model).load(save_policy_only(model, tmp_path / "half.zip", float16=True), device="cpu")
    buffers = {name for name, _ in model.policy.named_buffers()}
    assert "value_norm.running_mean" in buffers
    saved, restored = model.policy.state_dict(), loaded.policy.state_dict()
    changed = 0
    for name, p in saved.items():
        q = restored[name]
        assert q.dtype == p.dtype, name
        if name in buffers:
            assert th.equal(p, q), name
            continue
        normal = p.abs() >= 2.0**-14
        assert th.all((q - p).abs()[normal] <= p.abs()[normal] * 2.0**-11), name
        assert th.all((q - p).abs()[~normal] <= 2.0**-25), name
        changed += int(th.count_nonzero(q != p))
    assert changed > 0  # float32 weights do not all survive the rounding
    full = tmp_path / "full.zip"
    model.save(full)
    assert (tmp_path / "half.zip").stat().st_size < 0.5 * full.stat().st_size


def test_a_policy_only_zip_missing_its_weights_is_refused_by_name(make_model, tmp_path):
    model = make_model("mappo")
    slim_zip = save_policy_only(model, tmp_path / "slim.zip")
    broken = tmp_path / "broken.zip"
    with zipfile.ZipFile(slim_zip) as source, zipfile.ZipFile(broken, "w") as dest:
        for item in source.infolist():
            if item.filename != "policy.pth":
                dest.writestr(item, source.read(item.filename))
    with pytest.raises(RuntimeError, match=r"holds the state dicts \[\], expected \['policy'\]"):
        type(model).load(broken, device="cpu")


def test_the_slim_command_rewrites_a_zip_and_names_a_bad_one(make_model, zips, tmp_path, capsys):
    pytest.importorskip("rl_zoo3")
    from sb3_ma2dbt import slim

    source = tmp_path / "mat.zip"
    make_model("mat").save(source)
    slim.main([str(source), "-o", str(tmp_path / "out.zip"), "--float16"])
    out = capsys.readouterr().out
    assert f"{tmp_path / 'out.zip'}: policy-only (float16), {source.stat().st_size:,} → " in out
    assert type(make_model("mat")).load(tmp_path / "out.zip", device="cpu").policy.d_model == 16
    with pytest.raises(SystemExit) as stop:
        slim.main([str(zips["ppo"])])
    assert stop.value.code == 1
    assert "not a registered algorithm of this package" in capsys.readouterr().err
