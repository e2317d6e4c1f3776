"""An experiment spec: a YAML grid of algorithms × envs × seeds, checked in full before anything runs.

A spec (``experiments/*.yml`` holds the paper's) is a mapping with these keys:

============== ======== ==============================================================================
key            required what
============== ======== ==============================================================================
name           yes      the grid's folder under ``--out`` (letters, digits, ``._-``)
algos          yes      a list of registered names (``ma2dbt``, ``mat``, …, and SB3's ``ppo``), or of
                        ``{algo, label, hyperparams}`` for variants of one algorithm
envs           yes      a list of ``{id, kwargs, label, budget, score_range}`` (only ``id`` is required)
seeds          yes      training seeds: a list of distinct integers in ``[0, 1_000_000)``
budget         yes      team-steps per run (env transitions of the whole team), before ``--scale``
eval_episodes  yes      episodes of the final evaluation, on the seeds ``1_000_000 + i``
eval_every     no       team-steps between learning-curve evaluations (default: a tenth of the budget)
curve_episodes no       episodes per learning-curve point (default ``min(3, eval_episodes)``)
deterministic  no       most likely actions in every evaluation (default true)
metric         no       the score of the plots (default ``return``; any column of the evaluation)
hyperparams    no       ``{algo name: {key: value}}``, overrides for every variant of that algorithm
exclude        no       a list of ``{algo: label, env: label}`` cells of the grid not to run
description    no       free text; ``paper`` likewise (where the paper's budget is stated)
============== ======== ==============================================================================

Hyperparameters are each algorithm's ``zoo_configs/<algo>.yml`` entry for the env id; the spec's overrides
(top-level per algorithm, then per variant) replace keys of that entry (a ``policy_kwargs`` override
replaces the entry's ``policy_kwargs`` as a whole). ``n_timesteps`` is the spec's ``budget`` (× ``--scale``),
never an override; an env's ``kwargs`` update the entry's ``env_kwargs``. IPPO counts its budget in
agent-steps: the runner gives it ``budget × n_agents`` so that every algorithm sees the same team-steps.

A run's directory is ``<algo label>/<env label>/seed_<seed>``; the labels default to the algorithm's name and
to the env id (with its kwargs, ``GoTogether-v0-steps_per_decision=3``, when the id appears more than once).
"""

from __future__ import annotations

import difflib
import importlib.resources
import json
import math
import re
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import yaml

import envs
from sb3_ma2dbt import registry

__all__ = [
    "ALGO_KEYS",
    "ENV_KEYS",
    "EVAL_SEED_OFFSET",
    "SB3_ALGORITHMS",
    "SPEC_DIR",
    "SPEC_KEYS",
    "AlgoSpec",
    "EnvSpec",
    "ExperimentSpec",
    "SpecError",
    "evaluation_seeds",
    "load_spec",
    "resolve_spec",
]

#: Evaluation episode ``i`` is reset with seed ``EVAL_SEED_OFFSET + i``; training seeds (and the seeds of
#: every training env copy, ``seed + j``) stay below it, so the two sets never meet.
EVAL_SEED_OFFSET = 1_000_000

#: Algorithms of SB3 itself that a spec may name, with their config in ``zoo_configs/``.
SB3_ALGORITHMS = ("ppo",)

SPEC_KEYS = (
    "name",
    "algos",
    "envs",
    "seeds",
    "budget",
    "eval_episodes",
    "eval_every",
    "curve_episodes",
    "deterministic",
    "metric",
    "hyperparams",
    "exclude",
    "description",
    "paper",
)
_REQUIRED = ("name", "algos", "envs", "seeds", "budget", "eval_episodes")
ALGO_KEYS = ("algo", "label", "hyperparams")
ENV_KEYS = ("id", "kwargs", "label", "budget", "score_range")
#: Config keys a spec may not override, and where their value comes from instead.
_NOT_OVERRIDES = {"n_timesteps": "the spec's budget", "env_kwargs": "the kwargs of envs[]"}
_SAFE = re.compile(r"^[A-Za-z0-9._=-]+$")


def _spec_dir() -> Path:
    """The repository's ``experiments/`` beside this package, else the installed ``sb3_ma2dbt.experiment_specs``."""
    source = Path(__file__).resolve().parents[2] / "experiments"
    if (source / "__init__.py").is_file():
        return source
    try:
        return Path(str(importlib.resources.files("sb3_ma2dbt.experiment_specs")))
    except ModuleNotFoundError:  # pragma: no cover - neither a source tree nor an install
        return source


#: The folder of the paper's specs (``experiments/*.yml``), in a source tree or a wheel install.
SPEC_DIR = _spec_dir()


def resolve_spec(name: str | Path) -> Path:
    """A spec's file: ``name`` itself when it exists, else the shipped ``experiments/<name>.yml``.

    :param name: a path, or the name of one of the paper's specs (``fig5_go_together``)
    :return: the path (which may not exist: :func:`load_spec` says so)
    """
    path = Path(name)
    if path.exists() or path.parent != Path("."):
        return path
    shipped = SPEC_DIR / (path.name if path.suffix == ".yml" else f"{path.name}.yml")
    return shipped if shipped.is_file() else path


class SpecError(ValueError):
    """A spec that cannot run, reported as one line naming the file and the key."""


def evaluation_seeds(episodes: int) -> list[int]:
    """The env seeds of the evaluation episodes (disjoint from every training seed).

    :param episodes: how many
    :return: ``[EVAL_SEED_OFFSET, EVAL_SEED_OFFSET + 1, …]``
    """
    return [EVAL_SEED_OFFSET + i for i in range(episodes)]


@dataclass(frozen=True)
class AlgoSpec:
    """One algorithm row of a grid.

    :param label: the row's name and folder
    :param algo: the registered name (``ma2dbt``, …, ``ppo``)
    :param hyperparams: overrides of the zoo config entry
    """

    label: str
    algo: str
    hyperparams: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EnvSpec:
    """One env column of a grid.

    :param label: the column's name and folder
    :param id: the gymnasium id
    :param kwargs: env kwargs over the config entry's ``env_kwargs``
    :param budget: this env's team-steps per run (None: the spec's)
    :param score_range: ``(low, high)`` mapped to 0 and 1 in the aggregate plots (None: min and max of the grid)
    """

    label: str
    id: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    budget: int | None = None
    score_range: tuple[float, float] | None = None


@dataclass(frozen=True)
class ExperimentSpec:
    """A checked spec (see the module docstring for the keys)."""

    name: str
    path: str
    algos: tuple[AlgoSpec, ...]
    envs: tuple[EnvSpec, ...]
    seeds: tuple[int, ...]
    budget: int
    eval_episodes: int
    eval_every: int
    curve_episodes: int
    deterministic: bool
    metric: str
    exclude: frozenset[tuple[str, str]]
    raw: dict[str, Any]

    def cells(self) -> list[tuple[AlgoSpec, EnvSpec]]:
        """The (algorithm, env) pairs that run, in spec order, without the excluded ones."""
        return [(a, e) for a in self.algos for e in self.envs if (a.label, e.label) not in self.exclude]


# ---------------------------------------------------------------------------------------------- helpers
def _did_you_mean(word: str, choices: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _integer(value: Any, where: str, minimum: int = 1) -> int:
    """An integer ≥ ``minimum``; YAML's ``5e6`` (a string to PyYAML) and ``5.0e+6`` are accepted when whole.

    :param value: the YAML value
    :param where: ``"<file>: key"`` for the message
    :param minimum: the smallest value allowed
    :return: the integer
    """
    number: float | None = None
    if isinstance(value, bool):
        number = None
    elif isinstance(value, int | float):
        number = value
    elif isinstance(value, str):
        try:
            number = float(value.replace("_", ""))
        except ValueError:
            number = None
    if number is None or not math.isfinite(number) or number != int(number):
        raise SpecError(f"{where} must be a whole number, got {value!r}")
    if number < minimum:
        raise SpecError(f"{where} must be ≥ {minimum}, got {value!r}")
    return int(number)


def _mapping(value: Any, where: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(isinstance(key, str) for key in value):
        raise SpecError(f"{where} must be a mapping of names, got {value!r}")
    return dict(value)


def _check_keys(given: Iterable[str], allowed: Sequence[str], where: str) -> None:
    for key in given:
        if key not in allowed:
            raise SpecError(f"{where}: unknown key {key!r}{_did_you_mean(key, allowed)}; allowed: {', '.join(allowed)}")


def _label(value: Any, where: str) -> str:
    if not isinstance(value, str) or not _SAFE.match(value) or value.startswith("."):
        raise SpecError(f"{where} must be a name of letters, digits and ._=- (a folder), got {value!r}")
    return value


def _unique(labels: Sequence[str], where: str) -> None:
    seen: set[str] = set()
    for label in labels:
        if label in seen:
            raise SpecError(f"{where}: the label {label!r} appears twice; give each entry its own label")
        seen.add(label)


# ---------------------------------------------------------------------------------------------- parts
def _known_algorithms() -> list[str]:
    return [*registry.ALGORITHMS, *SB3_ALGORITHMS]


def _parse_algos(value: Any, where: str) -> tuple[AlgoSpec, ...]:
    if not isinstance(value, list) or not value:
        raise SpecError(f"{where}: algos must be a non-empty list, got {value!r}")
    known = _known_algorithms()
    algos = []
    for i, item in enumerate(value):
        here = f"{where}: algos[{i}]"
        entry = {"algo": item} if isinstance(item, str) else _mapping(item, here)
        _check_keys(entry, ALGO_KEYS, here)
        name = entry.get("algo")
        if name not in known:
            raise SpecError(f"{here}: unknown algorithm {name!r}{_did_you_mean(str(name), known)}; known: {', '.join(known)}")
        label = _label(entry.get("label", name), f"{here}.label")
        algos.append(AlgoSpec(label, name, _mapping(entry.get("hyperparams"), f"{here}.hyperparams")))
    _unique([a.label for a in algos], f"{where}: algos")
    return tuple(algos)


def _slug(env_id: str, kwargs: dict[str, Any]) -> str:
    parts = [f"{key}={json.dumps(value, sort_keys=True)}" for key, value in sorted(kwargs.items())]
    slug = "-".join([env_id, *parts]).replace('"', "").replace(" ", "")
    return re.sub(r"[^A-Za-z0-9._=-]", "_", slug)


def _parse_envs(value: Any, where: str) -> tuple[EnvSpec, ...]:
    if not isinstance(value, list) or not value:
        raise SpecError(f"{where}: envs must be a non-empty list of {{id, kwargs}}, got {value!r}")
    entries = []
    for i, item in enumerate(value):
        here = f"{where}: envs[{i}]"
        entry = {"id": item} if isinstance(item, str) else _mapping(item, here)
        _check_keys(entry, ENV_KEYS, here)
        env_id = entry.get("id")
        if not isinstance(env_id, str) or env_id not in gym.registry:
            raise SpecError(
                f"{here}: unknown env {env_id!r}{_did_you_mean(str(env_id), gym.registry)}; this package's envs: "
                f"{', '.join(envs.ENV_MODULES)}"
            )
        entries.append((here, entry, env_id, _mapping(entry.get("kwargs"), f"{here}.kwargs")))
    counts = Counter(env_id for _, _, env_id, _ in entries)
    result = []
    for here, entry, env_id, kwargs in entries:
        default = env_id if counts[env_id] == 1 else _slug(env_id, kwargs)
        budget = None if entry.get("budget") is None else _integer(entry["budget"], f"{here}.budget")
        score_range = entry.get("score_range")
        if score_range is not None:
            ok = isinstance(score_range, list) and len(score_range) == 2
            ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) for x in score_range)
            if not ok or score_range[0] >= score_range[1]:
                raise SpecError(f"{here}.score_range must be [low, high] with low < high, got {score_range!r}")
            score_range = (float(score_range[0]), float(score_range[1]))
        result.append(EnvSpec(_label(entry.get("label", default), f"{here}.label"), env_id, kwargs, budget, score_range))
    _unique([e.label for e in result], f"{where}: envs")
    return tuple(result)


def _parse_seeds(value: Any, where: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not value:
        raise SpecError(f"{where}: seeds must be a non-empty list of integers, got {value!r}")
    for seed in value:
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < EVAL_SEED_OFFSET:
            raise SpecError(
                f"{where}: seeds must be integers in [0, {EVAL_SEED_OFFSET:_}) (below the evaluation seeds), got {seed!r}"
            )
    if len(set(value)) != len(value):
        raise SpecError(f"{where}: seeds must be distinct, got {value!r}")
    return tuple(value)


def _parse_exclude(value: Any, where: str, algos: Sequence[AlgoSpec], env_specs: Sequence[EnvSpec]) -> frozenset:
    if value is None:
        return frozenset()
    if not isinstance(value, list):
        raise SpecError(f"{where}: exclude must be a list of {{algo, env}}, got {value!r}")
    algo_labels, env_labels = [a.label for a in algos], [e.label for e in env_specs]
    cells = set()
    for i, item in enumerate(value):
        here = f"{where}: exclude[{i}]"
        entry = _mapping(item, here)
        _check_keys(entry, ("algo", "env"), here)
        if entry.get("algo") not in algo_labels:
            raise SpecError(f"{here}: no algorithm labelled {entry.get('algo')!r}; the spec's: {', '.join(algo_labels)}")
        if entry.get("env") not in env_labels:
            raise SpecError(f"{here}: no env labelled {entry.get('env')!r}; the spec's: {', '.join(env_labels)}")
        cells.add((entry["algo"], entry["env"]))
    return frozenset(cells)


# ---------------------------------------------------------------------------------------------- the whole
def load_spec(path: str | Path) -> ExperimentSpec:
    """Read and check a spec: keys, algorithms, envs and their kwargs, seeds, budgets, and every override.

    Each (algorithm, env) cell is checked against its zoo config entry (which must exist) as the runner will
    build it, so that a grid never stops at its 40th run on a typo.

    :param path: the YAML file (or the name of a shipped spec, see :func:`resolve_spec`)
    :return: the spec
    :raises SpecError: one line naming the file, the key and what is wrong
    """
    path = resolve_spec(path)
    where = str(path)
    try:
        text = Path(path).read_text()
    except OSError as error:
        raise SpecError(f"{where}: cannot read the spec ({error.strerror or error})") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise SpecError(f"{where}: not valid YAML ({' '.join(str(error).split())})") from None
    raw = _mapping(raw, where)
    _check_keys(raw, SPEC_KEYS, where)
    for key in _REQUIRED:
        if key not in raw:
            raise SpecError(f"{where}: missing key {key!r} (required: {', '.join(_REQUIRED)})")
    name = _label(raw["name"], f"{where}: name")
    algos = _parse_algos(raw["algos"], where)
    env_specs = _parse_envs(raw["envs"], where)
    seeds = _parse_seeds(raw["seeds"], where)
    budget = _integer(raw["budget"], f"{where}: budget")
    eval_episodes = _integer(raw["eval_episodes"], f"{where}: eval_episodes")
    eval_every = _integer(raw.get("eval_every", max(1, budget // 10)), f"{where}: eval_every")
    curve_episodes = _integer(raw.get("curve_episodes", min(3, eval_episodes)), f"{where}: curve_episodes")
    deterministic = raw.get("deterministic", True)
    if not isinstance(deterministic, bool):
        raise SpecError(f"{where}: deterministic must be true or false, got {deterministic!r}")
    metric = raw.get("metric", "return")
    if not isinstance(metric, str) or not metric:
        raise SpecError(f"{where}: metric must be the name of an evaluation column, got {metric!r}")
    shared = _mapping(raw.get("hyperparams"), f"{where}: hyperparams")
    names = [a.algo for a in algos]
    for algo in shared:
        if algo not in names:
            raise SpecError(f"{where}: hyperparams names {algo!r}, which is not among the spec's algos ({', '.join(names)})")
    algos = tuple(
        AlgoSpec(a.label, a.algo, {**_mapping(shared.get(a.algo), f"{where}: hyperparams.{a.algo}"), **a.hyperparams})
        for a in algos
    )
    spec = ExperimentSpec(
        name=name,
        path=where,
        algos=algos,
        envs=env_specs,
        seeds=seeds,
        budget=budget,
        eval_episodes=eval_episodes,
        eval_every=eval_every,
        curve_episodes=curve_episodes,
        deterministic=deterministic,
        metric=metric,
        exclude=_parse_exclude(raw.get("exclude"), where, algos, env_specs),
        raw=raw,
    )
    if not spec.cells():
        raise SpecError(f"{where}: exclude leaves no run")
    from sb3_ma2dbt.experiments.runner import check_cell  # the zoo and the algorithms: imported when checking

    for algo, env in spec.cells():
        check_cell(spec, algo, env)
    return spec
