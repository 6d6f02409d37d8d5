"""The one cache of loaded files for the workflows: HRNN models and twins, by path.

A tuning candidate runs in a worker process that receives paths, not objects (they pickle
cheaply); each process loads a file once and keeps it here. Files are read as they are at the
first load: a workflow that rewrites a model under the same path calls :func:`clear`.
"""

from __future__ import annotations

import functools
import pathlib
from typing import Any

from smactl.controller.core import hrnn


@functools.lru_cache(maxsize=16)
def _model(path: str) -> hrnn.HrnnModel:
    return hrnn.load(path)


@functools.lru_cache(maxsize=8)
def _twin(path: str) -> Any:
    from smactl.sim.plant.twin import load_twin

    return load_twin(path)


def load_model(path: str | pathlib.Path) -> hrnn.HrnnModel:
    """The HRNN model file ``path`` (``hrnn.HrnnModelError`` if unusable), loaded once."""
    return _model(str(path))


def load_twin(path: str | pathlib.Path) -> Any:
    """The twin file ``path`` as a ``sim.plant.twin.Twin`` (``ConfigError`` naming the key),
    loaded once."""
    return _twin(str(path))


def clear() -> None:
    _model.cache_clear()
    _twin.cache_clear()
