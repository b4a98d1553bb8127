"""Trained models shipped inside the package: ``load_pretrained("sacha")`` and ``load_pretrained("sacha_c")``.

Each model lies in ``sb3_sacha/data/models/NAME.zip`` beside its model card ``NAME.md`` (recipe, agent-steps, wall
time, machine, the command that reproduces it, its results). The command-line tools accept these names wherever
they take a model file (``sb3-sacha benchmark --policy sacha``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["MODELS_DIR", "PRETRAINED", "load_pretrained", "model_card", "pretrained_path"]

MODELS_DIR = Path(__file__).resolve().parent / "data" / "models"
#: name -> what it is
PRETRAINED: dict[str, str] = {
    "sacha": "SACHA (AttnPolicy)",
    "sacha_c": "SACHA(C) (AttnCommPolicy, with GCN communication)",
}


def pretrained_path(name: str) -> Path:
    """The zip of the shipped model ``name``; ValueError naming the known models otherwise."""
    if name not in PRETRAINED:
        raise ValueError(f"unknown pretrained model {name!r}; shipped: {', '.join(PRETRAINED)}")
    path = MODELS_DIR / f"{name}.zip"
    if not path.is_file():  # pragma: no cover - a broken installation
        raise FileNotFoundError(f"the shipped model {name!r} is missing from the installation: {path}")
    return path


def model_card(name: str) -> str:
    """The model card (markdown) of the shipped model ``name``."""
    return pretrained_path(name).with_suffix(".md").read_text()


def load_pretrained(name: str, env: Any = None, **kwargs: Any) -> Any:
    """Load the shipped model ``name`` (``"sacha"`` or ``"sacha_c"``) with ``SACHA.load(path, env=env, **kwargs)``."""
    from sb3_sacha.sacha import SACHA

    return SACHA.load(pretrained_path(name), env=env, **kwargs)
