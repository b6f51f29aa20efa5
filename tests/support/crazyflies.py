"""Stand-in Crazyflies for the bridge's unit tests: cflib's own sub-objects, autospec'd, so that
every call the bridge makes is checked against the real API."""

from unittest import mock

from cflib.crazyflie.commander import Commander
from cflib.crazyflie.extpos import Extpos
from cflib.crazyflie.high_level_commander import HighLevelCommander
from cflib.crazyflie.log import Log
from cflib.crazyflie.param import Param
from cflib.crazyflie.supervisor import Supervisor

from deploy.link import DroneLink, LinkError


class FakeCrazyflie:
    """Only the sub-objects the bridge uses, each autospec'd against cflib's class."""

    def __init__(self):
        self.high_level_commander = mock.create_autospec(HighLevelCommander, instance=True)
        self.commander = mock.create_autospec(Commander, instance=True)
        self.supervisor = mock.create_autospec(Supervisor, instance=True)
        self.extpos = mock.create_autospec(Extpos, instance=True)
        self.param = mock.create_autospec(Param, instance=True)
        self.log = mock.create_autospec(Log, instance=True)


def factory(fail=()):
    made = {}

    def make(cfg, timeout_s):
        if cfg.id in fail:
            raise LinkError(f"{cfg.id} ({cfg.uri}): Cannot find a Crazyradio Dongle")
        cf = FakeCrazyflie()
        closer = mock.Mock()
        made[cfg.id] = (cf, closer)
        return DroneLink(cfg, cf, closer)

    return make, made
