"""Small C kernels built on first use: the shared builder of :mod:`sb3_ma2dbt.common.fast_decode` and
:mod:`envs.escort.fast_step`.

A kernel is a C99 file shipped beside its Python module as package data (``envs/escort/fast_step.c``,
``sb3_ma2dbt/common/fast_decode.c``); :func:`source` reads it (through :mod:`importlib.resources`, so an installed
wheel works as well as a source tree), after any generated lines the module puts before it. :func:`build` compiles
the text once with the system C compiler (``$CC``, else Python's own ``CC``, ``cc``, ``gcc`` or ``clang``) into a
cache folder (:func:`cache_dir`: ``$SB3_MA2DBT_CACHE``, else ``$XDG_CACHE_HOME/sb3_ma2dbt`` or
``~/.cache/sb3_ma2dbt``; the callers fall back to the temporary folder) under a name holding the hash of the text,
the compiler, the flags and the platform, so two kernels, or two versions of one (an edited ``.c`` file), never
share a file; the caller loads it with ``ctypes``. Builds go to a temporary
folder beside the target and are renamed into place, so concurrent processes may build the same kernel.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import os
import pathlib
import shutil
import subprocess
import sys
import sysconfig
import tempfile

__all__ = ["build", "cache_dir", "compiler", "source"]


def cache_dir() -> pathlib.Path:
    """The folder compiled kernels are kept in.

    :return: ``$SB3_MA2DBT_CACHE``, else ``$XDG_CACHE_HOME/sb3_ma2dbt`` (default ``~/.cache/sb3_ma2dbt``)
    """
    if os.environ.get("SB3_MA2DBT_CACHE"):
        return pathlib.Path(os.environ["SB3_MA2DBT_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "sb3_ma2dbt"


def compiler() -> list[str] | None:
    """The C compiler's command words, or None when there is none.

    :return: the first of ``$CC``, Python's ``CC``, ``cc``, ``gcc``, ``clang`` found on the ``PATH``
    """
    for candidate in (os.environ.get("CC"), sysconfig.get_config_var("CC"), "cc", "gcc", "clang"):
        if candidate:
            words = candidate.split()
            if shutil.which(words[0]):
                return words
    return None


def source(package: str, name: str, prefix: str = "") -> str:
    """The text of the C file ``name`` shipped in ``package``, as :func:`build` takes it.

    A ``#line`` directive after ``prefix`` makes the compiler's messages name the file and its own line numbers.

    :param package: the package the file lies in (the calling module's ``__package__``)
    :param name: the file's name (``fast_step.c``)
    :param prefix: lines put before the file (the ``#define`` lines a module generates), empty by default
    :return: ``prefix``, the ``#line`` directive, then the file's text
    :raises OSError: when the file is missing (an install without its package data)
    """
    text = importlib.resources.files(package).joinpath(name).read_text(encoding="utf-8")
    return f'{prefix}#line 1 "{name}"\n{text}'


def build(source: str, stem: str, directory: pathlib.Path, flags: list[str]) -> pathlib.Path:
    """Compile ``source`` into a shared library in ``directory`` (once per source, compiler and flags).

    :param source: the C source
    :param stem: the start of the library's file name (the rest is the hash of source, compiler, flags, platform)
    :param directory: the cache folder (created if missing)
    :param flags: compiler flags (``-shared`` and ``-fPIC`` included); ``-lm`` is appended
    :return: the library's path
    :raises RuntimeError: without a compiler, or when the compilation fails
    """
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set $CC)")
    tag = hashlib.sha256("\n".join([source, " ".join(cc + flags), sys.platform]).encode()).hexdigest()[:16]
    suffix = ".dll" if sys.platform == "win32" else ".so"
    target = directory / f"{stem}_{tag}{suffix}"
    if target.exists():
        return target
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=directory) as work:  # build aside, then rename: safe for concurrent builds
        src = pathlib.Path(work) / f"{stem}.c"
        src.write_text(source)
        out = pathlib.Path(work) / f"lib{suffix}"
        result = subprocess.run([*cc, *flags, "-o", str(out), str(src), "-lm"], capture_output=True, text=True, timeout=300)
        if result.returncode != 0:
            raise RuntimeError(f"{' '.join(cc)} failed: {result.stderr.strip()[-2000:]}")
        os.replace(out, target)
    return target
