"""A fresh install: the wheel ships zoo_configs/ and the C kernels, envs/ stand alone, clear errors for a missing zip or extra,
and constraints/oldest.txt in step with setup.cfg's lower bounds."""

import configparser
import os
import pathlib
import shutil
import subprocess
import sys
import zipfile

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

from envs import native
from sb3_ma2dbt import IPPO, MA2DBT, MA2DT, MADDPG, MAPPO, MAT
from sb3_ma2dbt.common.extras import COMMANDS, EXTRAS

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _run(code: str, cwd: pathlib.Path, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=300, env=env)


def test_import_envs_loads_neither_torch_nor_sb3_ma2dbt(tmp_path):
    code = (
        "import sys, envs, envs.escort, envs.masks, envs.composite\n"
        "env = envs.escort.parallel_env(); env.reset(seed=0)\n"
        "heavy = {'torch', 'stable_baselines3', 'sb3_contrib', 'sb3_ma2dbt'}\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & heavy))"
    )
    out = _run(code, tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize("cls", [MA2DBT, MA2DT, MAT, MAPPO, MADDPG, IPPO])
def test_loading_a_missing_zip_names_the_path(cls, tmp_path):
    missing = tmp_path / "nowhere" / "model.zip"
    with pytest.raises(FileNotFoundError, match=r"No such model zip: .*nowhere.*model\.zip"):
        cls.load(missing)
    with pytest.raises(FileNotFoundError, match=r"nowhere.*model \(nor with \.zip\)"):
        cls.load(tmp_path / "nowhere" / "model")


@pytest.mark.parametrize("module", sorted(COMMANDS))
def test_a_missing_zoo_extra_is_one_line_naming_the_install(module, tmp_path):
    # Block rl_zoo3's import (as if the zoo extra were not installed), then run the command as `python -m`.
    code = (
        "import runpy, sys\n"
        "sys.modules['rl_zoo3'] = None\n"
        f"sys.argv = [{module!r}, '--help']\n"
        f"runpy.run_module({module!r}, run_name='__main__', alter_sys=True)\n"
    )
    out = _run(code, tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith(f"{COMMANDS[module]}: error: rl_zoo3") and 'pip install "sb3_ma2dbt[zoo]"' in lines[0]


def test_a_missing_extra_in_a_library_import_is_an_exception_naming_the_install(tmp_path):
    code = "import sys\nsys.modules['rl_zoo3'] = None\nimport sb3_ma2dbt.zoo\n"
    out = _run(code, tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 1
    assert "MissingExtraError: rl_zoo3 not installed; install the 'zoo' extra: pip install \"sb3_ma2dbt[zoo]\"" in out.stderr


def _requirements() -> dict[str, list[Requirement]]:
    cfg = configparser.ConfigParser()
    cfg.read(ROOT / "setup.cfg")
    lines = {"install_requires": cfg["options"]["install_requires"]}
    lines.update(cfg["options.extras_require"])
    return {key: [Requirement(line) for line in value.strip().splitlines() if line.strip()] for key, value in lines.items()}


def test_every_dependency_has_both_bounds_and_extras_name_their_modules():
    for where, requirements in _requirements().items():
        for req in requirements:
            ops = {spec.operator for spec in req.specifier}
            assert ops == {">=", "<"} or ops == {"=="}, f"{where}: {req} needs a tested lower and a breaking upper bound"
    declared = {req.name.replace("-", "_").lower() for req in _requirements()["zoo"]}
    assert {m.lower() for m in EXTRAS["zoo"]} <= declared
    assert "tensorboard" in {req.name for req in _requirements()["tensorboard"]}


def test_oldest_constraints_pin_every_lower_bound():
    pins = {}
    for line in (ROOT / "constraints" / "oldest.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            req = Requirement(line)
            pins[req.name.lower()] = Version(next(iter(req.specifier)).version)
    for where, requirements in _requirements().items():
        for req in requirements:
            if req.name == "torch":  # a CPU wheel of an older torch is not installable here (docs/versions.md)
                continue
            lower = [Version(s.version) for s in req.specifier if s.operator in (">=", "==")]
            assert pins.get(req.name.lower()) == lower[0], (
                f"{where}: {req} but constraints/oldest.txt pins {pins.get(req.name)}"
            )


@pytest.fixture(scope="module")
def installed_wheel(tmp_path_factory) -> tuple[pathlib.Path, pathlib.Path]:
    """The wheel built from this tree, and the folder it is installed into alone (``pip install --target``)."""
    tmp = tmp_path_factory.mktemp("wheel")
    # Built from a copy without the tree's build outputs: setuptools' build/ and *.egg-info/ of an earlier build
    # would put files in the wheel that the package data no longer names.
    outputs = ("build", "dist", "*.egg-info", ".git", "__pycache__", ".*_cache", "logs", ".venv", ".v", ".v-*")
    source = shutil.copytree(ROOT, tmp / "src", ignore=shutil.ignore_patterns(*outputs))
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"), str(source)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = (tmp / "dist").glob("sb3_ma2dbt-*.whl")
    target = tmp / "site"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert install.returncode == 0, install.stderr[-2000:]
    return wheel, target


def test_the_wheel_ships_the_zoo_configs_and_the_clis_find_them(installed_wheel, tmp_path):
    wheel, target = installed_wheel
    names = set(zipfile.ZipFile(wheel).namelist())
    configs = sorted(p.name for p in (ROOT / "zoo_configs").glob("*.yml"))
    assert configs and all(f"sb3_ma2dbt/zoo_configs/{name}" in names for name in configs)
    specs = sorted(p.name for p in (ROOT / "experiments").glob("*.yml"))
    assert specs and all(f"sb3_ma2dbt/experiment_specs/{name}" in names for name in specs)
    # Installed from the wheel alone (no source tree on the path), the zoo finds every config without -conf.
    code = (
        "import sb3_ma2dbt, sb3_ma2dbt.zoo as zoo\n"
        f"assert sb3_ma2dbt.__file__.startswith({str(target)!r}), sb3_ma2dbt.__file__\n"
        f"assert str(zoo.CONFIG_DIR).startswith({str(target)!r}), zoo.CONFIG_DIR\n"
        "print(' '.join(sorted(p.name for p in zoo.CONFIG_DIR.glob('*.yml'))), zoo.config_path('ma2dbt').is_file())\n"
        "from sb3_ma2dbt.experiments.spec import resolve_spec\n"
        "print(resolve_spec('fig5_go_together').is_file(), resolve_spec('fig5_go_together').parent.name)"
    )
    out = _run(code, tmp_path, env={**os.environ, "PYTHONPATH": str(target)})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == [*configs, "True", "True", "experiment_specs"]


@pytest.mark.skipif(native.compiler() is None, reason="no C compiler")
def test_the_wheel_ships_the_c_kernels_and_an_install_compiles_them(installed_wheel, tmp_path):
    wheel, target = installed_wheel
    kernels = sorted(str(p.relative_to(ROOT)) for package in ("envs", "sb3_ma2dbt") for p in (ROOT / package).rglob("*.c"))
    assert kernels == ["envs/escort/fast_step.c", "sb3_ma2dbt/common/fast_decode.c"]
    names = set(zipfile.ZipFile(wheel).namelist())
    assert all(kernel in names for kernel in kernels)
    # From the installed wheel alone, into an empty cache: both kernels build, load and run.
    cache = tmp_path / "cache"
    code = (
        "import envs, numpy as np\n"
        "from envs.escort import fast_step, parallel_env\n"
        "from sb3_ma2dbt.common import fast_decode\n"
        f"assert envs.__file__.startswith({str(target)!r}) and fast_decode.__file__.startswith({str(target)!r})\n"
        "assert fast_step.load_library() is not None and fast_decode.load_library() is not None\n"
        "env = parallel_env(fast=True)\n"
        "env.reset(seed=0)\n"
        "env.step({a: np.zeros(len(env.nvec), dtype=np.int64) for a in env.agents})\n"
        "print(env.fast, env.t)\n"
    )
    out = _run(code, tmp_path, env={**os.environ, "PYTHONPATH": str(target), "SB3_MA2DBT_CACHE": str(cache)})
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["True", "1"]
    # The same text as this tree's kernels (the cache file names hold its hash), so the same libraries.
    from envs.escort import fast_step
    from sb3_ma2dbt.common import fast_decode

    built = sorted(p.name for p in cache.iterdir())
    here = sorted(
        native.build(module._source(), stem, tmp_path / "here", module._FLAGS).name
        for module, stem in ((fast_step, "escort_step"), (fast_decode, "ma2dbt_decide"))
    )
    assert built == here


def test_the_zoo_configs_are_those_beside_the_imported_package():
    """A source tree on the path reads its own zoo_configs/, even where another checkout is installed (editable)."""
    import sb3_ma2dbt
    from sb3_ma2dbt import zoo

    assert zoo.CONFIG_DIR == pathlib.Path(sb3_ma2dbt.__file__).resolve().parent.parent / "zoo_configs"
    assert zoo.config_path("ma2dbt").is_file()


def test_the_main_job_help_shows_its_real_name_and_defaults(capsys):
    from sb3_ma2dbt.__main__ import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps lines
    assert text.startswith("usage: python -m sb3_ma2dbt")
    assert "--num-threads NUM_THREADS" in text and "(default: 1)" in text and "(default: 20000)" in text
