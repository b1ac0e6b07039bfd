"""Shared fixtures: shipped scenarios are loaded once per test session."""

from __future__ import annotations

import functools

import pytest

import tdeadrc


@functools.lru_cache(maxsize=None)
def _load(name: str):
    return tdeadrc.load_scenario(name)


@functools.lru_cache(maxsize=None)
def _results(name: str):
    return tdeadrc.simulate_all(_load(name), record=True)


@pytest.fixture(scope="session")
def paper_results():
    """``paper_results("paper-4.2")`` -> {controller name: Result} (cached)."""
    return _results


@pytest.fixture(scope="session")
def paper_scenario():
    return _load
