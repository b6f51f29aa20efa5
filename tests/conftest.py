import pytest

from tests.support.bus import Bus


def pytest_addoption(parser):
    parser.addoption("--run-slow", action="store_true", help="also run the long sweeps")
    parser.addoption(
        "--run-hardware", action="store_true", help="also run the tests that need a Crazyflie"
    )


def pytest_collection_modifyitems(config, items):
    if not config.getoption("--run-slow"):
        skip = pytest.mark.skip(reason="long sweep: run with --run-slow")
        for item in items:
            if "slow" in item.keywords:
                item.add_marker(skip)
    if config.getoption("--run-hardware"):
        return
    hw = pytest.mark.skip(reason="needs Crazyflie hardware: run with --run-hardware")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(hw)


@pytest.fixture
def bus(tmp_path):
    """A router on a free loopback port, and the world and agents started on it by the test."""
    b = Bus(tmp_path)
    try:
        yield b
    finally:
        b.close()
