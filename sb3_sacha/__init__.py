"""sb3-sacha: SACHA (Lin & Ma, RA-L 2023) for partially observable MAPF, as a Stable-Baselines3 extension."""

import os

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as _file_handler:
    __version__ = _file_handler.read().strip()

__all__ = ["__version__"]
