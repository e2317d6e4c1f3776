"""The native-code builder (envs/native.py): kernels are real .c files, read as package data, rebuilt when edited."""

import ctypes
import pathlib
import sys

import pytest

from envs import native
from envs.escort import fast_step
from sb3_ma2dbt.common import fast_decode

needs_compiler = pytest.mark.skipif(native.compiler() is None, reason="no C compiler")
FLAGS = ["-O2", "-std=c99", "-Wall", "-fPIC", "-shared"]


@pytest.mark.parametrize(("module", "name"), [(fast_step, "fast_step.c"), (fast_decode, "fast_decode.c")])
def test_each_kernel_is_the_c_file_beside_its_module(module, name):
    text = (pathlib.Path(module.__file__).parent / name).read_text(encoding="utf-8")
    assert "#include <math.h>" in text
    assert module._source().endswith(f'#line 1 "{name}"\n{text}')


def test_the_escort_defines_are_generated_before_the_file():
    head = fast_step._source().split("#line 1", 1)[0].splitlines()
    tables = (fast_step._KD, fast_step._KI, fast_step._S, fast_step._SD, fast_step._M, fast_step._POINTERS)
    assert len(head) == sum(map(len, tables))
    assert head[0] == "#define KD_HALF 0"
    assert f"#define S_TERMINATED {fast_step._S.index('TERMINATED')}" in head
    assert head[-1] == f"#define P_{fast_step._POINTERS[-1]} {len(fast_step._POINTERS) - 1}"


@needs_compiler
@pytest.mark.parametrize(("module", "stem"), [(fast_step, "escort_step"), (fast_decode, "ma2dbt_decide")])
def test_kernels_compile_without_warnings(module, stem, tmp_path):
    """Both kernels, with the flags they are built with, are ``-Wall -Wextra`` clean."""
    native.build(module._source(), f"{stem}_warnings", tmp_path, [*module._FLAGS, "-Wall", "-Wextra", "-Werror"])


@pytest.fixture
def kernel_package(tmp_path, monkeypatch):
    """A package ``kpkg`` holding one C file, ``k.c``, importable for the duration of a test."""
    package = tmp_path / "src" / "kpkg"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    monkeypatch.syspath_prepend(str(tmp_path / "src"))
    yield package
    sys.modules.pop("kpkg", None)


@needs_compiler
def test_an_edited_c_file_is_rebuilt(kernel_package, tmp_path):
    cache = tmp_path / "cache"
    libraries = []
    for value in (1, 2, 1):
        (kernel_package / "k.c").write_text(f"int answer(void) {{ return {value}; }}\n")
        path = native.build(native.source("kpkg", "k.c"), "k", cache, FLAGS)
        lib = ctypes.CDLL(str(path))
        assert lib.answer() == value
        libraries.append(path)
    assert libraries[0] != libraries[1] and libraries[2] == libraries[0]  # one file per text; the old one is reused
    assert sorted(p.name for p in cache.iterdir()) == sorted({p.name for p in libraries})


@needs_compiler
def test_compiler_errors_name_the_c_file_and_its_line(kernel_package, tmp_path):
    (kernel_package / "k.c").write_text("int answer(void) {\n    return missing;\n}\n")
    with pytest.raises(RuntimeError, match=r"k\.c:2:"):
        native.build(native.source("kpkg", "k.c", prefix="#define UNUSED 0\n"), "k", tmp_path, FLAGS)


def test_a_missing_c_file_falls_back_with_a_warning(monkeypatch):
    def missing(package, name, prefix=""):
        raise FileNotFoundError(f"no {name} in {package}")

    monkeypatch.setattr(native, "source", missing)
    monkeypatch.setattr(fast_step, "_LIBRARY", None)
    monkeypatch.setattr(fast_step, "_LOAD_TRIED", False)
    monkeypatch.setattr(fast_step, "_ERROR", "")
    with pytest.warns(RuntimeWarning, match=r"numpy step.*no fast_step\.c in envs\.escort"):
        assert fast_step.load_library() is None
    monkeypatch.setattr(fast_decode, "_read_source", missing)
    monkeypatch.setattr(fast_decode, "_LIBRARY", None)
    monkeypatch.setattr(fast_decode, "_LOAD_TRIED", False)
    with pytest.warns(RuntimeWarning, match=r"torch path.*no fast_decode\.c in sb3_ma2dbt\.common"):
        assert fast_decode.load_library() is None
