"""Where rerun's viewer binary is, and rerun's usage analytics off (no rerun import here).

rerun reads its analytics switch from ``$XDG_CONFIG_HOME/rerun/analytics.json`` (what
``rerun analytics disable`` writes; no environment variable turns it off). ``analytics_off``
points ``XDG_CONFIG_HOME`` of this process, and so of every viewer it spawns, at a directory of
Saguri's own (``~/.cache/saguri/rerun-config``) whose file says disabled. It runs when
``services.nodes.viewer`` is imported, before rerun is, so every entry point that logs to rerun
(the viewer service, ``saguri replay --to-rrd``, ``saguri view``) has analytics off.
``SAGURI_RERUN_ANALYTICS=on`` leaves rerun's own configuration alone.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

from shared.config import ConfigError


def viewer_binary() -> Path:
    """The ``rerun`` viewer of this Python environment (beside its interpreter, where pip puts
    it even when the environment is not activated), else the one on PATH."""
    beside = Path(sys.executable).with_name("rerun")
    if beside.is_file() and os.access(beside, os.X_OK):
        return beside
    found = shutil.which("rerun")
    if found:
        return Path(found)
    raise ConfigError(f"the rerun viewer binary is neither beside {sys.executable} nor on "
                      f"PATH; install this project (it brings rerun-sdk) into this environment")


def config_home() -> Path:
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "saguri" / "rerun-config"


def _write_disabled(home: Path) -> None:
    path = home / "rerun" / "analytics.json"
    if path.is_file():
        try:
            if json.loads(path.read_text()).get("analytics_enabled") is False:
                return
        except ValueError:
            pass
    try:  # rerun's own command writes its own format
        subprocess.run([str(viewer_binary()), "analytics", "disable"], capture_output=True,
                       timeout=30, env={**os.environ, "XDG_CONFIG_HOME": str(home)},
                       check=True)
        if json.loads(path.read_text()).get("analytics_enabled") is False:
            return
    except (ConfigError, OSError, ValueError, subprocess.SubprocessError):
        pass
    path.parent.mkdir(parents=True, exist_ok=True)
    data = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    path.write_text(json.dumps({"analytics_enabled": False, "analytics_id": uuid.uuid4().hex,
                                "metadata": {}, "config_file_path": str(path),
                                "data_dir_path": str(data / "rerun" / "analytics")}))


def analytics_off() -> None:
    """Turn rerun's analytics off for this process and the viewers it starts."""
    if os.environ.get("SAGURI_RERUN_ANALYTICS", "").lower() == "on":
        return
    home = config_home()
    try:
        _write_disabled(home)
    except OSError as e:
        logging.getLogger("saguri.viewer").warning(
            "cannot write %s (%s): rerun keeps its own analytics setting (`rerun analytics "
            "disable` turns it off)", home, e)
        return
    os.environ["XDG_CONFIG_HOME"] = str(home)
