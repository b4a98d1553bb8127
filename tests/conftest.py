"""Shared pytest fixtures: where the MovingAI maps and scenarios live.

By default the data shipped inside the package (``sb3_sacha/data/maps``, ``sb3_sacha/data/scen``), so a fresh
clone needs nothing beside it; ``$SB3_SACHA_MAPS`` / ``$SB3_SACHA_SCENS`` (their first folder) override that.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pytest

from sb3_sacha.envs.maps import MAPS_PATH_ENV, SCEN_PATH_ENV, SHIPPED_MAPS_DIR, SHIPPED_SCEN_DIR

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session", autouse=True)
def _temporary_files_in_pytest(tmp_path_factory):
    """The system's temporary folder, for the tests and their subprocesses, inside pytest's own (cleaned) folders.

    The fallback files of failed saves (``keep_in_temp``) and SB3's logger folders would otherwise pile up in /tmp.
    """
    folder = str(tmp_path_factory.mktemp("tempdir"))
    saved_tempdir, saved_env = tempfile.tempdir, os.environ.get("TMPDIR")
    tempfile.tempdir = folder
    os.environ["TMPDIR"] = folder
    yield folder
    tempfile.tempdir = saved_tempdir
    if saved_env is None:
        os.environ.pop("TMPDIR", None)
    else:
        os.environ["TMPDIR"] = saved_env


def _env_dir(env_var: str, default: Path) -> Path:
    """The first folder listed in ``env_var``, else ``default``."""
    listed = [entry for entry in os.environ.get(env_var, "").split(os.pathsep) if entry]
    return Path(listed[0]).resolve() if listed else default


def _shared_dir() -> Path:
    env = os.environ.get("SB3_SACHA_SHARED")
    return Path(env).resolve() if env else (REPO_ROOT.parent / "shared").resolve()


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The optional reference data folder ($SB3_SACHA_SHARED, else ``<repo>/../shared``); skips the test without it."""
    path = _shared_dir()
    if not path.is_dir():
        pytest.skip(f"reference data not found at {path} (optional: set SB3_SACHA_SHARED)")
    return path


@pytest.fixture(scope="session")
def maps_dir() -> Path:
    """Folder of MovingAI ``.map`` files: $SB3_SACHA_MAPS, else the shipped ``sb3_sacha/data/maps``."""
    path = _env_dir(MAPS_PATH_ENV, SHIPPED_MAPS_DIR)
    if not path.is_dir() or not any(path.glob("*.map")):
        pytest.fail(f"MovingAI maps missing: expected .map files in {path} (unset {MAPS_PATH_ENV} to use the shipped maps)",
                    pytrace=False)
    return path


@pytest.fixture(scope="session")
def scen_dir() -> Path:
    """Folder of MovingAI ``.scen`` files: $SB3_SACHA_SCENS, else the shipped ``sb3_sacha/data/scen``."""
    path = _env_dir(SCEN_PATH_ENV, SHIPPED_SCEN_DIR)
    if not path.is_dir() or not any(path.glob("*.scen")):
        pytest.fail(f"MovingAI scenarios missing: expected .scen files in {path} "
                    f"(unset {SCEN_PATH_ENV} to use the shipped scenarios)", pytrace=False)
    return path


@pytest.fixture
def record_envs(monkeypatch):
    """``record_envs(module)``: every ``POMAPFEnv`` that ``module`` builds from then on, in order (a list it fills)."""
    from sb3_sacha.envs import POMAPFEnv

    def record_in(module) -> list:
        built: list = []

        def recording_env(*args, **kwargs) -> POMAPFEnv:
            built.append(POMAPFEnv(*args, **kwargs))
            return built[-1]

        monkeypatch.setattr(module, "POMAPFEnv", recording_env)
        return built

    return record_in
