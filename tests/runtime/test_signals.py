"""A process that waits on its stop event stops on SIGTERM, however many come and whenever
they land: the handler must not take the event's lock, which the waiting main thread may hold
(a world hung that way for good after its launcher's kill -9)."""

import os
import signal
import subprocess
import sys
import time

from tests.support.bus import child_env

CHILD = """
from runtime.process import stop_on_signals
with stop_on_signals() as stop:
    print("ready", flush=True)
    while not stop.wait(0.0005):
        pass
print("stopped", flush=True)
"""


def test_a_storm_of_sigterms_stops_a_process_waiting_on_its_stop_event():
    for _ in range(8):
        p = subprocess.Popen(
            [sys.executable, "-c", CHILD], stdout=subprocess.PIPE, text=True, env=child_env()
        )
        assert p.stdout.readline().strip() == "ready"
        for _ in range(400):
            time.sleep(0.00005)
            try:
                os.kill(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                break
        try:
            out, _ = p.communicate(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            raise AssertionError("the process hung in its signal handler") from None
        # Stopped, or past the block (Python's own handler back) ended by a later SIGTERM.
        assert (p.returncode == 0 and out.strip() == "stopped") or p.returncode == -signal.SIGTERM
