"""A bus observer for tests that cannot share a session with the processes they watch (another
network namespace): prints one JSON line per liveliness change and per agent status, stamped
with the wall clock, until stdin closes or it is terminated.

    python -m tests.support.observer ENDPOINT
"""

import json
import sys
import threading
import time

from bus_schemas import keys
from bus_schemas.messages import AgentStatus, SchemaError, decode
from runtime.process import liveliness_change
from runtime.session import BusConfig, open_session

_lock = threading.Lock()


def emit(**row) -> None:
    with _lock:
        print(json.dumps({"t": time.time(), **row}), flush=True)


def on_alive(sample) -> None:
    change = liveliness_change(sample)
    if change is not None:
        emit(kind="alive", agent=change[0], alive=change[1])


def on_status(sample) -> None:
    try:
        st = decode(sample.payload.to_bytes(), AgentStatus, key=str(sample.key_expr))
    except SchemaError:
        return
    emit(kind="status", agent=st.agent_id, state=st.state, peers_alive=list(st.peers_alive))


def main() -> None:
    with open_session(BusConfig(connect=(sys.argv[1],)), wait_s=30) as s:  # the router may start late
        s.liveliness().declare_subscriber(keys.ALL_ALIVE, on_alive, history=True)
        s.declare_subscriber(keys.ALL_STATUS, on_status)
        emit(kind="ready")
        sys.stdin.read()  # until the test closes our stdin


if __name__ == "__main__":
    main()
