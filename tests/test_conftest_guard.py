"""The collection guard of ``tests/conftest.py``: no test argument may share a plugin fixture's name."""

from __future__ import annotations

from types import SimpleNamespace

from tests.conftest import PLUGIN_FIXTURES, plugin_fixture_clashes


def test_an_argument_named_benchmark_is_a_clash_and_others_are_not() -> None:
    items = [
        SimpleNamespace(nodeid="tests/test_a.py::test_x[main_job-0]", fixturenames=["tmp_path", "benchmark"]),
        SimpleNamespace(nodeid="tests/test_a.py::test_x[baselines-1]", fixturenames=["tmp_path", "benchmark"]),
        SimpleNamespace(nodeid="tests/test_b.py::test_y", fixturenames=["section", "mocker", "monkeypatch"]),
        SimpleNamespace(nodeid="tests/test_c.py::test_z", fixturenames=["section", "tmp_path"]),
    ]
    assert plugin_fixture_clashes(items) == ["tests/test_a.py::test_x: benchmark", "tests/test_b.py::test_y: mocker"]


def test_pytests_own_fixtures_are_not_refused() -> None:
    assert PLUGIN_FIXTURES.isdisjoint({"tmp_path", "monkeypatch", "capsys", "request", "tmp_path_factory", "recwarn"})
