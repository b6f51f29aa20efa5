"""How tests start the project's console scripts: the installed script beside this Python, or
its module when the script is not installed."""

import sys
from pathlib import Path


def console(script: str, module: str) -> list[str]:
    path = Path(sys.executable).with_name(script)
    return [str(path)] if path.exists() else [sys.executable, "-m", module]
