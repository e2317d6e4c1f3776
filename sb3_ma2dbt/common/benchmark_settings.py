"""Hyperparameters of a benchmark (or the main job) in an RL Zoo-style YAML file of ``zoo_configs/``, every key checked.

A settings file holds sections (one per algorithm, or per row of a benchmark's table), each a mapping env id → RL Zoo
entry; a file of several benchmarks (``zoo_configs/benchmarks.yml``, :data:`BENCHMARKS_FILE`) holds one such
mapping of sections per benchmark. :func:`load_benchmark_settings` reads one benchmark's sections and checks every
entry against the algorithm that its section builds, as the zoo checks an entry of ``<algo>.yml``
(:mod:`sb3_ma2dbt.common.config_checks`): an unknown key (of the algorithm, of its policy or of ``VecNormalize``), an
RL Zoo key the benchmark does not read, an unknown or missing section or env are one
:class:`~sb3_ma2dbt.common.config_checks.ZooInputError` naming the file, the entry and the key, with the closest
valid key. No zoo extra needed (the main job runs on a plain ``pip install .``).
"""

from __future__ import annotations

import copy
from collections.abc import Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from sb3_ma2dbt.common.config_checks import (
    CONFIG_DIR,
    ZOO_KEYS,
    ZooInputError,
    accepted_arguments,
    check_hyperparameters,
    check_policy_kwargs,
    did_you_mean,
)

__all__ = [
    "BENCHMARKS",
    "BENCHMARKS_FILE",
    "ENV_KEYS",
    "EntryFormat",
    "Section",
    "benchmark_settings",
    "check_entry",
    "load_benchmark_settings",
    "split_entry",
]

#: The settings of the main job and of the benchmarks that are not :mod:`~sb3_ma2dbt.benchmarks.toy_learning`'s.
BENCHMARKS_FILE = CONFIG_DIR / "benchmarks.yml"
#: The benchmark sections of :data:`BENCHMARKS_FILE` (each read and checked by its module).
BENCHMARKS = ("main_job", "baseline_choice", "baselines", "coordination")


@dataclass(frozen=True)
class Section:
    """One section of a settings file: the algorithm its entries build and the env ids it holds an entry for.

    :param cls: the algorithm class every entry of the section builds (its constructor's arguments are the valid keys)
    :param env_ids: the env ids the section must hold an entry for (and the only ones it may hold)
    :param zoo_name: the RL Zoo name whose zoo-only rules apply (``"ippo"``: IPPO's env arguments are the zoo's
        ``n_envs``); None where the benchmark builds the class itself, so every constructor argument is a valid key
    """

    cls: type[BaseAlgorithm]
    env_ids: tuple[str, ...]
    zoo_name: str | None = None


@dataclass(frozen=True)
class EntryFormat:
    """What the reader of a settings file takes from an entry, beyond the algorithm's own arguments.

    :param reader: who reads the file, for the messages (``"the toy benchmark"``)
    :param zoo_keys: the RL Zoo keys (:data:`~sb3_ma2dbt.common.config_checks.ZOO_KEYS`) it reads; any other RL Zoo
        key in an entry is an error
    :param required: keys every entry must hold
    :param instead: RL Zoo key → where that setting lives instead (the key's error says so)
    :param replacements: the key of an entry that maps an integer ≥ 1 to keys replacing the entry's at that value
        (None: entries have none)
    :param replaced: what those integers are, for the messages (``"k"``)
    :param section_kind: what a section is, for the messages (``"algorithm section"``)
    """

    reader: str
    zoo_keys: frozenset[str] = frozenset({"n_envs", "policy", "policy_kwargs", "normalize"})
    required: tuple[str, ...] = ("n_envs", "policy")
    instead: Mapping[str, str] = field(default_factory=dict)
    replacements: str | None = None
    replaced: str = "k"
    section_kind: str = "section"


def _check_normalize(entry: Mapping[str, Any], where: str) -> None:
    """Raise :class:`ZooInputError` unless ``normalize`` is a bool or a mapping of ``VecNormalize``'s arguments.

    :param entry: the entry
    :param where: ``"<file> entry <section>/<env id>"`` for the message
    """
    normalize = entry.get("normalize", False)
    if isinstance(normalize, dict):
        valid = sorted((accepted_arguments(VecNormalize) or set()) - {"venv"})
        for key in normalize:
            if key not in valid:
                raise ZooInputError(f"{where}: unknown normalize key {key!r} for VecNormalize{did_you_mean(key, valid)}")
    elif not isinstance(normalize, bool):
        raise ZooInputError(f"{where}: normalize must be true, false or a mapping of VecNormalize's arguments")


def check_entry(section: Section, entry: dict[str, Any], entry_format: EntryFormat, where: str) -> None:
    """Raise :class:`ZooInputError` for a key of ``entry`` that the reader would not build as written.

    :param section: what the entry's section builds
    :param entry: the entry (its replacements already applied)
    :param entry_format: what the reader takes from an entry
    :param where: ``"<file> entry <section>/<env id>"`` for the message
    """
    for key, instead in entry_format.instead.items():
        if key in entry:
            raise ZooInputError(f"{where}: key {key!r} is not read by {entry_format.reader}: {instead}")
    cls = section.cls
    check_hyperparameters(section.zoo_name or cls.__name__, cls, entry, where)
    unused = sorted((ZOO_KEYS - entry_format.zoo_keys) & set(entry))
    if unused:
        raise ZooInputError(
            f"{where}: key {unused[0]!r} is not read by {entry_format.reader} (it reads {sorted(entry_format.zoo_keys)})"
        )
    for key in entry_format.required:
        if key not in entry:
            raise ZooInputError(f"{where}: no {key!r}")
    if "policy" in entry and entry["policy"] not in cls.policy_aliases:
        raise ZooInputError(f"{where}: unknown policy {entry['policy']!r}; choose one of {list(cls.policy_aliases)}")
    if not isinstance(entry.get("policy_kwargs", {}), dict):
        raise ZooInputError(f"{where}: policy_kwargs must be a mapping here, got {entry['policy_kwargs']!r}")
    check_policy_kwargs(cls, entry, where)
    _check_normalize(entry, where)


def _check_section(
    name: str, section: Section, entries: Any, entry_format: EntryFormat, path: str | Path, prefix: str
) -> None:
    """Check one section's entries (see :func:`load_benchmark_settings`).

    :param name: the section's key in the file
    :param section: what it builds
    :param entries: its value in the file
    :param entry_format: what the reader takes from an entry
    :param path: the file, for the messages
    :param prefix: ``"<benchmark>/"`` in a file of several benchmarks, else ``""``
    """
    if not isinstance(entries, dict):
        raise ZooInputError(f"{path}: no section {prefix + name!r} (a mapping of env id → entry)")
    for env_id in entries:
        if env_id not in section.env_ids:
            raise ZooInputError(
                f"{path}: {prefix}{name}: unknown env {env_id!r}{did_you_mean(str(env_id), list(section.env_ids))}"
            )
    replacements_key = entry_format.replacements
    for env_id in section.env_ids:
        where = f"{path} entry {prefix}{name}/{env_id}"
        entry = entries.get(env_id)
        if not isinstance(entry, dict):
            raise ZooInputError(f"{where}: missing ({entry_format.reader} needs an entry for each of {list(section.env_ids)})")
        if replacements_key is None:
            check_entry(section, entry, entry_format, where)
            continue
        replacements = entry.get(replacements_key, {})
        if not isinstance(replacements, dict) or not all(isinstance(v, int) and v >= 1 for v in replacements):
            raise ZooInputError(
                f"{where}: {replacements_key} must map {entry_format.replaced} (an integer ≥ 1) to replacements, "
                f"got {replacements!r}"
            )
        base = {key: value for key, value in entry.items() if key != replacements_key}
        check_entry(section, base, entry_format, where)
        for value, replaced in replacements.items():
            if not isinstance(replaced, dict) or replacements_key in replaced:
                raise ZooInputError(
                    f"{where} at {entry_format.replaced} = {value}: expected a mapping of replacements, got {replaced!r}"
                )
            check_entry(section, {**base, **replaced}, entry_format, f"{where} at {entry_format.replaced} = {value}")


def load_benchmark_settings(
    path: str | Path,
    sections: Mapping[str, Section],
    entry_format: EntryFormat,
    *,
    benchmark: str | None = None,
    benchmarks: Collection[str] = (),
) -> dict[str, dict[str, dict[str, Any]]]:
    """Read and check a settings file: section → env id → RL Zoo entry, every key checked against its algorithm.

    Every section of ``sections`` must be there with an entry for each of its env ids, and nothing else: an unknown
    section, env or key, an RL Zoo key the reader does not read or a missing required key are errors naming the
    file, the entry and the key. An entry with replacements is checked as it is built at each value it names and
    at any other.

    :param path: the YAML file
    :param sections: section name → what its entries build
    :param entry_format: what the reader takes from an entry
    :param benchmark: in a file of several benchmarks (:data:`BENCHMARKS_FILE`), the top-level key whose value holds
        the sections; None: the sections are the file's top level
    :param benchmarks: with ``benchmark``, every top-level key the file may hold (the other benchmarks are not
        checked here, their modules check them)
    :return: section → env id → entry (an entry's replacements a mapping of integer → keys), as in the file
    :raises ZooInputError: for anything the reader would not build as written
    """
    with open(path) as f:
        document = yaml.safe_load(f) or {}
    if not isinstance(document, dict):
        raise ZooInputError(f"{path}: expected a mapping of sections, got {type(document).__name__}")
    prefix = ""
    if benchmark is not None:
        known = list(benchmarks) or [benchmark]
        for name in document:
            if name not in known:
                raise ZooInputError(f"{path}: unknown benchmark section {name!r}{did_you_mean(str(name), known)}")
        if not isinstance(document.get(benchmark), dict):
            raise ZooInputError(f"{path}: no benchmark section {benchmark!r} (a mapping of {entry_format.section_kind}s)")
        document, prefix = document[benchmark], f"{benchmark}/"
    for name in document:
        if name not in sections:
            raise ZooInputError(
                f"{path}: unknown {entry_format.section_kind} {prefix + str(name)!r}{did_you_mean(str(name), list(sections))}"
            )
    for name, section in sections.items():
        _check_section(name, section, document.get(name), entry_format, path, prefix)
    return document


def benchmark_settings(
    benchmark: str, sections: Mapping[str, Section], entry_format: EntryFormat, path: str | Path = BENCHMARKS_FILE
) -> dict[str, dict[str, dict[str, Any]]]:
    """One benchmark's sections of :data:`BENCHMARKS_FILE` (or ``path``), read and checked.

    :param benchmark: a name of :data:`BENCHMARKS`
    :param sections: section name → what its entries build
    :param entry_format: what the benchmark takes from an entry
    :param path: the YAML file (a copy of :data:`BENCHMARKS_FILE`, say)
    :return: section → env id → entry
    :raises ZooInputError: as :func:`load_benchmark_settings`
    """
    return load_benchmark_settings(path, sections, entry_format, benchmark=benchmark, benchmarks=BENCHMARKS)


#: The RL Zoo keys that :func:`split_entry` takes apart (``policy_kwargs`` is an argument of the algorithm).
ENV_KEYS = frozenset(ZOO_KEYS - {"policy_kwargs"})


def split_entry(entry: Mapping[str, Any], zoo_keys: Collection[str] = ENV_KEYS) -> tuple[dict[str, Any], dict[str, Any]]:
    """An entry's RL Zoo keys and the algorithm's keyword arguments, apart (fresh copies, in the file's order).

    :param entry: an entry of :func:`load_benchmark_settings` (no replacements left)
    :param zoo_keys: the keys that are not the algorithm's arguments (``n_envs``, ``policy``, ``normalize``, …)
    :return: (those keys, the algorithm's keyword arguments, ``policy_kwargs`` included)
    """
    zoo = {key: value for key, value in entry.items() if key in zoo_keys}
    kwargs = {key: value for key, value in entry.items() if key not in zoo_keys}
    return copy.deepcopy(zoo), copy.deepcopy(kwargs)
