"""The rerun viewer as a process of its own: found in the installed rerun-sdk, started on a
loopback port with its usage analytics off (`viewer_env`; see `coordinator.view`'s module doc),
or reused when one already listens there."""

from __future__ import annotations

import logging
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

log = logging.getLogger("coordinator.view")

DEFAULT_VIEWER_PORT = 9876


class ViewError(RuntimeError):
    """Raised when the view cannot start: no sink, or the viewer does not come up."""


def viewer_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for a rerun viewer or CLI with usage analytics off (see the module doc)."""
    env = dict(os.environ if base is None else base)
    env.pop("FORCE_RERUN_ANALYTICS", None)
    env["CI"] = env.get("CI") or "1"
    env["RERUN_APP_ONLY"] = "true"  # what rr.spawn sets: skips the first-run opt-in notice
    return env


def rerun_executable() -> str:
    """The native ``rerun`` binary of the installed rerun-sdk (the ``rerun`` script in the venv's
    bin only wraps it in a Python process, which a terminate would not pass on), else ``rerun``
    on PATH."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / "rerun"
        if exe.is_file():
            return str(exe)
    except ImportError:
        pass
    found = shutil.which(
        "rerun", path=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}"
    )
    if found:
        return found
    raise ViewError("no rerun executable: install rerun-sdk (pip install rerun-sdk)")


def port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def spawn_viewer(port: int = DEFAULT_VIEWER_PORT, *, timeout_s: float = 15.0) -> str:
    """Start a rerun viewer on 127.0.0.1:``port`` (or reuse one already listening there) and
    return its gRPC URL. The viewer runs in its own session: it stays open after the view ends.

    Raises:
        ViewError: no rerun executable, or the viewer did not listen within ``timeout_s``.
    """
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    if port_open(port):
        log.info("a rerun viewer already listens on port %d: using it", port)
        return url
    cmd = [rerun_executable(), "--port", str(port), "--bind", "127.0.0.1", "--expect-data-soon"]
    errors = tempfile.TemporaryFile()  # the viewer's log, for the error message if it fails
    proc = subprocess.Popen(
        cmd,
        env=viewer_env(),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=errors,
        start_new_session=True,
    )
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if port_open(port):
            time.sleep(0.5)  # without a display it listens, then fails
            if proc.poll() is None:
                return url
        if proc.poll() is not None:
            errors.seek(0)
            text = re.sub(r"\x1b\[[0-9;]*m", "", errors.read()[-4000:].decode(errors="replace"))
            why = [ln for ln in text.splitlines() if ln.startswith("Error")] or ["no message"]
            raise ViewError(
                f"the rerun viewer exited with code {proc.returncode} before listening on port "
                f"{port} ({why[-1][:300]}); without a display use --save FILE --no-spawn"
            )
        time.sleep(0.1)
    raise ViewError(f"the rerun viewer did not listen on port {port} within {timeout_s:g} s")
