"""Shared pytest fixtures: where the MovingAI benchmark data (../shared) lives."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


def _shared_dir() -> Path:
    env = os.environ.get("SB3_SACHA_SHARED")
    return Path(env).resolve() if env else (REPO_ROOT.parent / "shared").resolve()


def _maps_dir() -> Path:
    env = os.environ.get("SB3_SACHA_MAPS")
    return Path(env).resolve() if env else _shared_dir() / "maps"


def _scen_dir() -> Path:
    env = os.environ.get("SB3_SACHA_SCENS")
    return Path(env).resolve() if env else _shared_dir() / "scen"


@pytest.fixture(scope="session", autouse=True)
def _sb3_sacha_data_env():
    """Point SB3_SACHA_MAPS / SB3_SACHA_SCENS at the shared data unless the caller already set them."""
    os.environ.setdefault("SB3_SACHA_MAPS", str(_shared_dir() / "maps"))
    os.environ.setdefault("SB3_SACHA_SCENS", str(_shared_dir() / "scen"))
    yield


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The shared data folder: $SB3_SACHA_SHARED, else ``<repo>/../shared``."""
    path = _shared_dir()
    if not path.is_dir():
        pytest.fail(
            f"shared data missing: expected {path} (set SB3_SACHA_SHARED, or place the MovingAI data in ../shared)",
            pytrace=False,
        )
    return path


@pytest.fixture(scope="session")
def maps_dir() -> Path:
    """Folder of MovingAI ``.map`` files: $SB3_SACHA_MAPS, else ``<shared>/maps``."""
    path = _maps_dir()
    if not path.is_dir() or not any(path.glob("*.map")):
        pytest.fail(
            f"MovingAI maps missing: expected .map files in {path} "
            "(download them from https://movingai.com/benchmarks/mapf.html and set SB3_SACHA_MAPS)",
            pytrace=False,
        )
    return path


@pytest.fixture(scope="session")
def scen_dir() -> Path:
    """Folder of MovingAI ``.scen`` files: $SB3_SACHA_SCENS, else ``<shared>/scen``."""
    path = _scen_dir()
    if not path.is_dir() or not any(path.glob("*.scen")):
        pytest.fail(
            f"MovingAI scenarios missing: expected .scen files in {path} "
            "(download them from https://movingai.com/benchmarks/mapf.html and set SB3_SACHA_SCENS)",
            pytrace=False,
        )
    return path
