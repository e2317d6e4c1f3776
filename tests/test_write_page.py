"""Pages and result files are written atomically (sb3_ma2dbt/common/save_util.py): ``write_atomic`` and ``write_page``."""

import pathlib

import pytest

from sb3_ma2dbt.common import save_util
from sb3_ma2dbt.common.save_util import TMP_MARK, write_atomic, write_page


def test_write_page_makes_the_missing_folders_and_returns_the_path(tmp_path: pathlib.Path) -> None:
    out = tmp_path / "docs" / "results" / "page.md"
    assert not out.parent.exists()
    written = write_page(str(out), "# Title\n\n± 0.5 × 2 — done\n")
    assert written == out and isinstance(written, pathlib.Path)
    assert out.read_text() == "# Title\n\n± 0.5 × 2 — done\n"
    assert write_page(out, "second\n") == out  # an existing folder and page: replaced
    assert out.read_text() == "second\n"
    assert sorted(p.name for p in out.parent.iterdir()) == ["page.md"]  # no partial copy left


def test_an_existing_page_survives_a_write_that_fails_while_encoding(tmp_path: pathlib.Path) -> None:
    out = write_page(tmp_path / "page.md", "the old page\n")
    with pytest.raises(UnicodeEncodeError):
        write_page(out, "a new page with a lone surrogate \ud800\n")  # cannot be encoded
    assert out.read_text() == "the old page\n"
    assert [p.name for p in tmp_path.iterdir()] == ["page.md"]


def test_an_existing_page_survives_a_write_that_fails_after_writing(tmp_path: pathlib.Path, monkeypatch) -> None:
    """The new content reached the partial copy, then the disk failed (fsync): the page is still the old one."""
    out = write_page(tmp_path / "page.md", "the old page\n")
    seen = []

    def failing_fsync(fd: int) -> None:
        partial = [p for p in tmp_path.iterdir() if TMP_MARK in p.name]
        seen.extend((p.name, p.read_text()) for p in partial)
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(save_util.os, "fsync", failing_fsync)
    with pytest.raises(OSError, match="No space left"):
        write_atomic(out, "the new page\n")
    assert len(seen) == 1 and seen[0][0].startswith(".page.md" + TMP_MARK) and seen[0][1] == "the new page\n"
    assert out.read_text() == "the old page\n"
    assert [p.name for p in tmp_path.iterdir()] == ["page.md"]  # the partial copy was removed
    monkeypatch.undo()  # the disk works again
    write_atomic(out, "the new page\n")
    assert out.read_text() == "the new page\n"
