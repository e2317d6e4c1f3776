"""Shared fixtures: the registered algorithms (``sb3_ma2dbt.registry``) and a tiny model of each.

The feature tests (``test_save_load.py``, ``test_deterministic.py``, ``test_logging.py``, ``test_bad_input.py``)
take the ``algorithm`` fixture, which runs them once per registered algorithm, and build models with
``make_model(name)``: the registry's tiny settings on ``entry.n_envs`` copies of ``CoordinationGame-v0``, with a
tiny transformer for the MA2DBT family; ``rollout_steps(model)`` is a budget of one rollout (or, off-policy,
of one ``train_freq``) in the algorithm's own timesteps (team-steps; IPPO: agent-steps).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.type_aliases import TrainFrequencyUnit

from sb3_ma2dbt import MA2DBT, registry
from sb3_ma2dbt.registry import AlgorithmEntry

th.set_num_threads(1)  # tiny networks on a shared machine: one thread is the fastest and the same everywhere

ENV_ID = "CoordinationGame-v0"
#: The transformer's tiny size (width 16, DeLighT depths 2 to 4) for MA2DBT and its presets (MAT's preset too:
#: the user's policy kwargs win, its block options are merged).
SMALL_TRANSFORMER: dict[str, Any] = {"d_model": 16, "transformer_kwargs": {"delight_n_min": 2, "delight_n_max": 4}}


def _tiny_env(entry: AlgorithmEntry, env_id: str = ENV_ID, seed: int = 0) -> Any:
    """The env of a tiny run: ``entry.n_envs`` team views in a VecEnv, or the id itself for IPPO.

    IPPO builds SuperSuit's per-agent VecEnv from the id (``n_copies`` given by :func:`_build_model`, or as saved
    when loading).

    :param entry: the algorithm
    :param env_id: a registered env id
    :param seed: seed of the env copies
    :return: the env to pass to the constructor or to ``load``
    """
    return make_vec_env(env_id, n_envs=entry.n_envs, seed=seed) if entry.team_view else env_id


def _build_model(name: str, env: Any = ENV_ID, seed: int = 0, **kwargs: Any) -> BaseAlgorithm:
    """A tiny model of a registered algorithm on CPU.

    :param name: the registry name
    :param env: an env id (built by :func:`_tiny_env`) or an env the algorithm takes
    :param seed: the model's seed
    :param kwargs: constructor arguments over the registry's tiny ones (``policy_kwargs`` merged over the tiny size)
    :return: the model
    """
    entry = registry.algorithm(name)
    cls = entry.load()
    settings = {**entry.tiny, **kwargs}
    if issubclass(cls, MA2DBT):
        settings["policy_kwargs"] = {**SMALL_TRANSFORMER, **settings.get("policy_kwargs", {})}
    if not entry.team_view:
        settings.setdefault("n_copies", entry.n_envs)
    if isinstance(env, str):
        env = _tiny_env(entry, env, seed)
    return cls("MlpPolicy", env, seed=seed, device="cpu", **settings)


def _rollout_steps(model: BaseAlgorithm) -> int:
    """Timesteps of one rollout (on-policy) or of one ``train_freq`` (off-policy), over all the model's envs.

    :param model: the model
    :return: ``n_steps × num_envs`` (IPPO's envs are agent slots: agent-steps), or ``train_freq × n_envs``
    """
    if isinstance(model, OnPolicyAlgorithm):
        return model.n_steps * model.env.num_envs
    assert isinstance(model, OffPolicyAlgorithm) and model.train_freq.unit == TrainFrequencyUnit.STEP
    return model.train_freq.frequency * model.n_envs


@pytest.fixture(params=list(registry.ALGORITHMS.values()), ids=list(registry.ALGORITHMS))
def algorithm(request: pytest.FixtureRequest) -> AlgorithmEntry:
    """Each registered algorithm's entry in turn."""
    return request.param


@pytest.fixture(scope="session")
def make_model() -> Callable[..., BaseAlgorithm]:
    """:func:`_build_model`: ``make_model(name, env=..., seed=..., **kwargs)``."""
    return _build_model


@pytest.fixture(scope="session")
def make_env() -> Callable[..., Any]:
    """:func:`_tiny_env`: ``make_env(entry, env_id=..., seed=...)``."""
    return _tiny_env


@pytest.fixture(scope="session")
def rollout_steps() -> Callable[[BaseAlgorithm], int]:
    """:func:`_rollout_steps`: ``rollout_steps(model)``, a budget unit that fits every algorithm."""
    return _rollout_steps


#: Fixture names that common pytest plugins define (pytest-benchmark, pytest-mock, pytest-xdist, pytest-cov,
#: pytest-asyncio, pytest-datadir, syrupy, Faker, pytest-httpserver, pytest-freezer, requests-mock). Where such a
#: plugin is installed, a test argument of the same name is the plugin's: CI's machine has pytest-benchmark, and
#: one parametrized argument named ``benchmark`` stopped the whole run with an INTERNALERROR. The names are refused
#: at collection, on every machine, so the clash shows here and not only where the plugin happens to be.
PLUGIN_FIXTURES = frozenset(
    {
        "benchmark",
        "benchmark_weave",
        "mocker",
        "class_mocker",
        "module_mocker",
        "package_mocker",
        "session_mocker",
        "worker_id",
        "testrun_uid",
        "cov",
        "no_cover",
        "event_loop",
        "datadir",
        "shared_datadir",
        "original_datadir",
        "snapshot",
        "faker",
        "httpserver",
        "freezer",
        "requests_mock",
    }
)


def plugin_fixture_clashes(items: list[Any]) -> list[str]:
    """The tests (node id without parameters) that take an argument named like a plugin's fixture.

    :param items: collected test items (anything with ``nodeid`` and ``fixturenames``)
    :return: sorted ``"<test>: <name>"`` lines, empty when nothing clashes
    """
    return sorted(
        {
            f"{item.nodeid.split('[')[0]}: {name}"
            for item in items
            for name in getattr(item, "fixturenames", ())
            if name in PLUGIN_FIXTURES
        }
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Refuse test arguments that a plugin's fixture of the same name would take over (:data:`PLUGIN_FIXTURES`)."""
    clashes = plugin_fixture_clashes(items)
    if clashes:
        raise pytest.UsageError(
            "test arguments named like a pytest plugin's fixture (rename them; see tests/conftest.py "
            "PLUGIN_FIXTURES):\n  " + "\n  ".join(clashes)
        )
