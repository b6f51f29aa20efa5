import pytest


def pytest_addoption(parser):
    parser.addoption("--run-slow", action="store_true", help="also run the long sweeps")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--run-slow"):
        return
    skip = pytest.mark.skip(reason="long sweep: run with --run-slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
    hw = pytest.mark.skip(reason="needs Crazyflie hardware")
    for item in items:
        if "hardware" in item.keywords:
            item.add_marker(hw)
