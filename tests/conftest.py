"""Shared pytest configuration. Area fixtures live in tests/fixtures_<area>.py."""

from __future__ import annotations

import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent

pytest_plugins: list[str] = ["tests.fixtures_link", "tests.fixtures_control"]


@pytest.fixture(scope="session")
def repo_root() -> pathlib.Path:
    return REPO
