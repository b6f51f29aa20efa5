"""Which way imports run (docs/architecture.md), checked in a fresh interpreter per module."""

import json
import subprocess
import sys

import pytest

PROJECT = (
    "agent",
    "bus_schemas",
    "coordinator",
    "deploy",
    "experiments",
    "scenario",
    "sim_crazyflie",
    "sim_world",
)


def imported_by(module: str) -> set[str]:
    """The top-level modules (project packages and a few heavy libraries) that importing
    ``module`` loads."""
    code = (
        f"import json, sys; import {module}; "
        "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    return set(json.loads(out.stdout))


@pytest.mark.parametrize(
    ("module", "never"),
    [
        # The contract imports nobody's code.
        ("bus_schemas.messages", set(PROJECT) - {"bus_schemas"} | {"zenoh", "numba"}),
        ("runtime.process", set(PROJECT) - {"bus_schemas"}),
        # The planning core knows no bus, no scenario file, no simulator.
        ("agent.planner", {"zenoh", "scenario", "sim_world", "coordinator", "deploy", "mcap"}),
        # The onboard agent process needs neither the scenario files nor the simulator.
        ("agent.cli", {"scenario", "sim_world", "coordinator", "deploy", "experiments", "torch"}),
        # Flight code knows nothing simulated and does not plan.
        ("deploy.cli", {"scenario", "sim_world", "sim_crazyflie", "experiments", "numba"}),
        # The world process does not plan.
        ("sim_world.process", {"coordinator", "deploy", "experiments", "torch"}),
    ],
)
def test_imports_run_one_way(module, never):
    loaded = imported_by(module)
    assert not (loaded & never), f"{module} imports {sorted(loaded & never)}"


def test_the_world_process_does_not_load_the_agent_process():
    code = "import sys, sim_world.process; print('agent.node' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
