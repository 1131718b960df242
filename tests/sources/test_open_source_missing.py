"""A --source path that is not there says so (not "not a recording folder")."""

from __future__ import annotations

from pathlib import Path

import pytest

from stereotrack.sources.base import open_source


@pytest.mark.parametrize("spec", ["data/fruit-1", "/nonexistent/rec", "./rec"])
def test_missing_path_does_not_exist(spec: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(FileNotFoundError, match=rf"source '{spec}' does not exist; give a recording folder"):
        open_source(spec)


def test_unknown_scheme_is_named() -> None:
    with pytest.raises(FileNotFoundError, match=r"'foo:bar': not a recording folder and not a known scheme"):
        open_source("foo:bar")
