"""Package data: the maps, the scenarios and the zoo configs ship inside sb3_sacha, so a plain install needs nothing
beside it; the package's zoo configs are the top-level zoo_configs/ (the documented copy)."""

from __future__ import annotations

import filecmp
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import sb3_sacha
from sb3_sacha.envs.maps import SHIPPED_MAPS_DIR, SHIPPED_SCEN_DIR
from sb3_sacha.zoo.config import CONFIG_DIR, default_config

PACKAGE = Path(sb3_sacha.__file__).resolve().parent
REPO = Path(__file__).resolve().parent.parent
MAPS = ["random-32-32-10", "random-32-32-20", "random-64-64-10", "random-64-64-20", "den312d", "warehouse-10-20-10-2-1"]
#: files under sb3_sacha/data that must reach every install (the package-data globs of pyproject.toml)
SHIPPED = {"data/maps": "*.map", "data/scen": "*.scen", "data/zoo_configs": "*.yml", "data/models": "*.zip"}


def test_the_data_lives_inside_the_package() -> None:
    assert SHIPPED_MAPS_DIR == PACKAGE / "data" / "maps" and SHIPPED_SCEN_DIR == PACKAGE / "data" / "scen"
    assert sorted(p.stem for p in SHIPPED_MAPS_DIR.glob("*.map")) == sorted(MAPS)
    assert len(list(SHIPPED_SCEN_DIR.glob("*.scen"))) == 25 * len(MAPS)
    assert CONFIG_DIR == PACKAGE / "data" / "zoo_configs"
    assert default_config("sacha").is_file() and default_config("sacha_c").is_file()


def test_the_packaged_zoo_configs_are_the_top_level_ones() -> None:
    top = REPO / "zoo_configs"
    if not top.is_dir():
        pytest.skip("not a checkout: no top-level zoo_configs/")
    names = sorted(p.name for p in top.iterdir() if p.is_file())
    assert names == sorted(p.name for p in CONFIG_DIR.iterdir() if p.is_file()), "the two folders hold different files"
    _, differ, errors = filecmp.cmpfiles(top, CONFIG_DIR, names, shallow=False)
    assert not differ and not errors, (f"zoo_configs/ and sb3_sacha/data/zoo_configs/ differ in {differ + errors}: "
                                       "copy the edited file over the other")


def test_pyproject_ships_every_data_file() -> None:
    tomllib = pytest.importorskip("tomllib")
    pyproject = REPO / "pyproject.toml"
    if not pyproject.is_file():
        pytest.skip("not a checkout")
    globs = tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["package-data"]["sb3_sacha"]
    for folder, pattern in SHIPPED.items():
        assert f"{folder}/{pattern}" in globs
        assert list((PACKAGE / folder).glob(pattern)), folder


@pytest.mark.slow
def test_the_wheel_holds_the_data(tmp_path) -> None:
    """Builds a wheel of a copy of the sources (pip and setuptools, a few seconds) and looks inside."""
    if not (REPO / "pyproject.toml").is_file():
        pytest.skip("not a checkout")
    source = tmp_path / "src"
    shutil.copytree(PACKAGE, source / "sb3_sacha", ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "setup.cfg", "README.md"):
        shutil.copy2(REPO / name, source / name)
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                            str(tmp_path / "wheel"), str(source)], capture_output=True, text=True, cwd=tmp_path)
    if built.returncode != 0:
        pytest.skip(f"could not build a wheel here (setuptools missing?): {built.stderr.strip().splitlines()[-1:]}")
    (wheel,) = (tmp_path / "wheel").glob("sb3_sacha-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for folder, pattern in SHIPPED.items():
        for path in (PACKAGE / folder).glob(pattern):
            assert f"sb3_sacha/{folder}/{path.name}" in names
