"""Where the project's data folders are (``firmware_config/``, ``sim/``).

They live at the top of the source tree, beside the package, so that they read as data and not
code. ``HS_ROBOT_HOME`` points elsewhere (e.g. an installed copy of the repository).
"""

from __future__ import annotations

import os
from pathlib import Path


def project_root() -> Path:
    env = os.environ.get("HS_ROBOT_HOME")
    if env:
        return Path(env)
    return Path(__file__).resolve().parent.parent


def firmware_config_dir() -> Path:
    return project_root() / "firmware_config"


def sim_dir() -> Path:
    return project_root() / "sim"
