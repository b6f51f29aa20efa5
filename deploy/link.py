"""One Crazyflie's link through cflib, and a fleet's links opened together.

`DroneLink` wraps the cflib objects one drone needs (high-level commander, commander,
supervisor, extpos, param, log); `connect_fleet` opens every enabled drone in parallel through
an injected `LinkFactory` (the real one, `cflib_factory`, uses cflib's `SyncCrazyflie`; unit
tests pass autospec'd objects). cflib comes with the ``deploy`` extra and is imported where a
real link is opened.

Units, as cflib has them: the high-level commander's yaw is in radians, the low-level
setpoints' yaw in degrees (all zero here); positions are world-frame metres.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from deploy.fleet import DroneConfig, Fleet
from deploy.params import param_check, param_text
from deploy.takeoff import (
    PORT_SETPOINT_HL,
    HlcAnswers,
    SupervisorInfo,
    TakeoffTiming,
    confirm_takeoff,
)
from runtime.radio import radio_of

log = logging.getLogger("deploy")
# How long after its link opened a drone's parameter values may take to be read (cflib reads
# every value once, one request at a time): about a second alone on a radio, under 30 s for ten
# drones sharing one; thirty drones on three radios beside thirty agents on 2 cores took longer.
PARAMS_READ_S = 45.0


class LinkError(RuntimeError):
    """Raised when Crazyflie links cannot be opened; names the drones and why."""


class DroneLink:
    """One drone's cflib objects and the calls the bridge makes on them.

    ``cf`` is a `cflib.crazyflie.Crazyflie` (or an object with the same sub-objects); ``close``
    closes its link. Closing a link sends a zero setpoint, which cuts the motors: land first.
    """

    def __init__(
        self,
        cfg: DroneConfig,
        cf,
        close: Callable[[], None],
        param_types: dict[str, str] | None = None,
    ) -> None:
        self.cfg, self.cf, self._close = cfg, cf, close
        self.param_types = param_types or {}  # name -> cflib's struct type, from the TOC
        self.takeoff_timing = TakeoffTiming()
        self.hlc_answers = HlcAnswers()  # the high-level commander's answers (port 8)
        cf.add_port_callback(PORT_SETPOINT_HL, self.hlc_answers.on_packet)

    def apply_params(self) -> None:
        """Set the fleet file's firmware parameters, each written the way the firmware's
        parameter table types it (cflib's ``set_value`` takes text and parses it by type)."""
        for name, value in self.cfg.params.items():
            self.cf.param.set_value(name, param_text(value, self.param_types.get(name)))

    def read_param(self, name: str, timeout_s: float) -> str:
        """Ask the drone for param ``name`` and wait for its answer (cflib's text of the value);
        blocks up to ``timeout_s``. Raises `LinkError` on no answer."""
        return self._param_answers(
            name, lambda: self.cf.param.request_param_update(name), 1, timeout_s
        )

    def write_param(self, name: str, value: object, timeout_s: float) -> str:
        """Write param ``name`` (typed as the firmware's table types it), wait for the write's
        acknowledgement, then read it back from the drone: returns what it reads (a firmware
        may hold another value than was written, e.g. ``stabilizer.estimator`` reads the
        estimator running). Blocks up to ``timeout_s``; raises `LinkError` on no answer."""
        text = param_text(value, self.param_types.get(name))

        def write_then_read() -> None:
            self.cf.param.set_value(name, text)  # cflib queues both: answered in this order
            self.cf.param.request_param_update(name)

        return self._param_answers(name, write_then_read, 2, timeout_s)

    def _param_answers(self, name: str, send: Callable[[], None], n: int, timeout_s: float) -> str:
        group, _, short = name.partition(".")
        answers: list[str] = []
        got = threading.Event()

        def on_update(_name: str, value: str) -> None:
            answers.append(value)
            if len(answers) >= n:
                got.set()

        self._wait_params_read(max(timeout_s, PARAMS_READ_S))
        self.cf.param.add_update_callback(group=group, name=short, cb=on_update)
        try:
            send()
            if not got.wait(timeout_s):
                raise LinkError(f"{self.cfg.id}: no answer for param {name} in {timeout_s:g} s")
        finally:
            self.cf.param.remove_update_callback(group=group, name=short, cb=on_update)
        return answers[n - 1]

    def params_read(self) -> bool:
        """Whether cflib has read every parameter's value (once, after the link opened)."""
        return bool(getattr(self.cf.param, "is_updated", True))

    def _wait_params_read(self, timeout_s: float) -> None:
        """Wait until cflib has read every parameter's value, which it does once after the link
        opens: until then its ``set_value`` and ``request_param_update`` block up to 60 s of
        their own (``cflib/crazyflie/param.py``), which on a busy radio (many drones, each
        reading its hundreds of values) would hold a pre-flight past every bound of ours.
        Raises `LinkError` when they are not read within ``timeout_s``."""
        t_end = time.monotonic() + timeout_s
        while not self.params_read():
            if time.monotonic() >= t_end:
                raise LinkError(
                    f"{self.cfg.id}: its parameter values are not read yet {timeout_s:g} s "
                    "after its link opened (cflib reads them all once; a radio shared by many "
                    "drones reads them slowly)"
                )
            time.sleep(0.02)

    def start_log(
        self,
        name: str,
        variables: tuple[str, ...],
        period_ms: int,
        on_data: Callable[[dict], None],
    ):
        """Stream float log ``variables`` every ``period_ms`` to ``on_data`` (on cflib's
        thread); returns the cflib ``LogConfig`` to pass to `stop_log`. Raises `LinkError`
        when the firmware has no such variable."""
        from cflib.crazyflie.log import LogConfig  # the deploy extra

        conf = LogConfig(name=name, period_in_ms=period_ms)
        for v in variables:
            conf.add_variable(v, "float")
        conf.data_received_cb.add_callback(lambda _ts, data, _conf: on_data(data))
        try:
            self.cf.log.add_config(conf)
            conf.start()
        except (AttributeError, KeyError) as e:  # not in this firmware's TOC, or no link
            raise LinkError(f"{self.cfg.id}: cannot log {', '.join(variables)}: {e}") from None
        return conf

    def stop_log(self, conf) -> None:
        """Stop and delete a log block `start_log` made."""
        try:
            conf.stop()
            conf.delete()
        except Exception as e:  # a link already closing: its blocks go with it
            log.warning("%s: stopping log %s: %s", self.cfg.id, conf.name, e)

    def arm(self, on: bool) -> None:
        self.cf.supervisor.send_arming_request(on)

    def takeoff(self, height_m: float, duration_s: float) -> int:
        """Take off with the high-level commander (yaw in radians) and confirm it: blocks
        until the firmware answered the take-off 0 and its supervisor reports the drone
        flying, retrying EBUSY (`deploy.takeoff.confirm_takeoff`). Returns the take-offs
        sent; raises `TakeoffError` naming the drone.

        The notify-setpoint-stop first hands control to the high-level commander: a zero
        setpoint left by an earlier link's close (`deploy check`, a script) holds priority over
        it in the firmware, and the take-off would be ignored.
        """
        self.cf.commander.send_notify_setpoint_stop()
        return confirm_takeoff(
            self.cfg.id,
            lambda: self.cf.high_level_commander.takeoff(height_m, duration_s, yaw=0.0),
            self.hlc_answers,
            self.supervisor_info,
            self.takeoff_timing,
        )

    def supervisor_info(self) -> SupervisorInfo:
        """The supervisor's state, read from the drone now (blocks up to 0.2 s; cflib returns
        the last known bits, or 0, when no answer comes)."""
        return SupervisorInfo(int(self.cf.supervisor.read_bitfield()))

    def setpoint(self, p: np.ndarray) -> None:
        """Low-level position setpoint (yaw in degrees); must be streamed at >= 10 Hz."""
        self.cf.commander.send_position_setpoint(float(p[0]), float(p[1]), float(p[2]), 0.0)

    def land(self, duration_s: float) -> None:
        """Land with the high-level commander, then hand it the priority.

        In this order there is no gap (crazyflie-firmware ``commander.c``): the land plans
        from the current estimate while the streamed setpoint still holds, and the relaxed
        priority lets the landing through at the commander's next step. The other order leaves
        the stopped planner's null setpoints (motors off) in charge until the land arrives.
        After this no low-level setpoint may follow: one would stop the landing.
        """
        self.cf.high_level_commander.land(0.0, duration_s, yaw=0.0)
        self.cf.commander.send_notify_setpoint_stop()

    def estop(self) -> None:
        self.cf.supervisor.send_emergency_stop()

    def keepalive(self) -> None:
        """The firmware's emergency-stop watchdog: sent only while the bridge is healthy."""
        self.cf.supervisor.send_emergency_stop_watchdog()

    def extpos(self, p: np.ndarray) -> None:
        """External position [m], world frame (the Kalman estimator fuses it)."""
        self.cf.extpos.send_extpos(float(p[0]), float(p[1]), float(p[2]))

    def extpose(self, p: np.ndarray, q: tuple[float, float, float, float]) -> None:
        """External pose: position [m] and attitude (qx, qy, qz, qw), world frame; the Kalman
        estimator corrects its yaw from it too (``crtp_localization_service.c``, type 8)."""
        self.cf.extpos.send_extpose(
            float(p[0]),
            float(p[1]),
            float(p[2]),
            float(q[0]),
            float(q[1]),
            float(q[2]),
            float(q[3]),
        )

    def start_telemetry(self, on_data: Callable[[str, dict], None], period_ms: int = 200) -> None:
        """Log battery, radio RSSI and the supervisor's state through cflib logging.

        Never raises for the firmware's table: a variable it lacks is left out (named in a
        warning), and a log block it refuses leaves the drone without telemetry (warned).
        """
        from cflib.crazyflie.log import LogConfig  # the deploy extra

        wanted = (("pm.vbat", "float"), ("radio.rssi", "uint8_t"), ("supervisor.info", "uint16_t"))
        toc = getattr(self.cf.log, "toc", None)
        present = [
            (n, k)
            for n, k in wanted
            if toc is None or toc.get_element_by_complete_name(n) is not None
        ]
        missing = sorted({n for n, _ in wanted} - {n for n, _ in present})
        if missing:
            log.warning("%s: not in the firmware's log table: %s", self.cfg.id, ", ".join(missing))
        conf = LogConfig(name="ibr-telemetry", period_in_ms=period_ms)
        for name, kind in present:
            conf.add_variable(name, kind)
        conf.data_received_cb.add_callback(lambda _ts, data, _conf: on_data(self.cfg.id, data))
        self.telemetry = conf
        try:
            self.cf.log.add_config(conf)
            conf.start()
        except (AttributeError, KeyError) as e:  # not in this firmware's TOC, or no link
            log.warning("%s: telemetry not started: %s", self.cfg.id, e)

    def watch(self, on_lost: Callable[[str, str], None]) -> None:
        """Call ``on_lost(drone id, why)`` (on cflib's thread) when cflib reports the link
        lost (``connection_lost``: its driver's link error, after which cflib closes the link
        and every send silently does nothing) or closed (``disconnected``, which our own
        `close` fires too: the caller tells them apart).

        On a Crazyradio's link it also stops cflib's latency pings: in cflib 0.1.34 a link
        error raised by a send (the radio driver's 2 s timeout) runs cflib's error handler under
        the Crazyflie's send lock, and its ``disconnected`` handler joins the ping thread, which
        waits on that lock: the sending thread hangs for good and ``connection_lost`` never
        fires. (The pings also cost each drone 10 packets a second of its radio; the radio
        driver's null packets keep the link busy, and its statistics give the link quality.) A
        ``udp://`` link keeps them: its send never blocks, and the pings are all that keeps an
        idle link alive for the firmware's 1 s radio activity timeout."""
        if radio_of(self.cfg.uri) != self.cfg.uri:  # a (simulated) Crazyradio's link
            self.cf.link_statistics.latency.stop()
        self.cf.connection_lost.add_callback(lambda _uri, why: on_lost(self.cfg.id, _short(why)))
        self.cf.disconnected.add_callback(lambda _uri: on_lost(self.cfg.id, "disconnected"))

    def close(self) -> None:
        """Close the link, cflib's latency pings stopped first: closing a ``udp://`` link under
        a running ping thread let it send on the closed socket, and cflib's error handler then
        tried to join that same thread from inside it (a ``RuntimeError`` in ``ping_thread``)."""
        self.cf.link_statistics.latency.stop()
        self._close()


LinkFactory = Callable[[DroneConfig, float], DroneLink]

# How long `close_links` waits for the slowest link. cflib's ``Crazyflie.close_link`` joins its
# incoming-packet thread with a 1 s timeout (``cflib/crazyflie/__init__.py``), so links closed
# one after another took up to a second each: thirty landed drones kept `deploy fly` closing
# for 30 s, past the launcher's wait, which killed it before it wrote its summary.
CLOSE_S = 10.0


def close_links(links: Iterable[DroneLink], timeout_s: float = CLOSE_S) -> None:
    """Close every link at once, a thread each, waiting at most ``timeout_s`` in all; a link
    that raises or does not close in time is logged by id, and the others close."""

    def close(link: DroneLink) -> None:
        try:
            link.close()
        except Exception as e:  # a link that will not close: logged, the others go on
            log.error("%s: closing the link failed: %s", link.cfg.id, e)

    threads = {
        link.cfg.id: threading.Thread(target=close, args=(link,), daemon=True) for link in links
    }
    for t in threads.values():
        t.start()
    t_end = time.monotonic() + timeout_s
    for k, t in threads.items():
        t.join(max(0.0, t_end - time.monotonic()))
        if t.is_alive():
            log.error("%s: its link did not close within %.1f s", k, timeout_s)


def _short(message: str) -> str:
    """cflib puts whole tracebacks into its error strings: keep the lines before them."""
    lines = []
    for line in message.splitlines():
        if not line.strip() or line.startswith("Traceback"):
            break
        lines.append(line.strip())
    return " ".join(lines) or message


def toc_cache_dir() -> str | None:
    """cflib's TOC cache folder for this user (``$XDG_CACHE_HOME`` or ``~/.cache``, then
    ``informed-br/cflib-toc``), or None when it cannot be made (cflib then fetches the whole
    tables at every connect: some 1000 entries on a Crazyflie 2.1).

    cflib keys a cached table by the firmware's TOC CRC, so a new firmware fetches afresh.
    """
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    path = Path(base) / "informed-br" / "cflib-toc"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        log.warning("no TOC cache (%s): connecting fetches the firmware's whole tables", e)
        return None
    return str(path)


def cflib_factory(cfg: DroneConfig, timeout_s: float) -> DroneLink:
    """Open one real link with cflib (blocks up to ``timeout_s``)."""
    import cflib.crtp  # the deploy extra
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    from deploy import simradio  # imports cflib: the deploy extra

    cflib.crtp.init_drivers()
    simradio.register()  # simradio:// URIs: the simulated Crazyradio (coordinator --radios)
    scf = SyncCrazyflie(cfg.uri, cf=Crazyflie(rw_cache=toc_cache_dir()))
    err: list[BaseException] = []

    def open_link() -> None:
        try:
            scf.open_link()
        except Exception as e:  # cflib raises plain Exception for a failed link
            err.append(e)

    t = threading.Thread(target=open_link, daemon=True)
    t.start()
    t.join(timeout_s)
    if t.is_alive() or err or not scf.is_link_open():
        if scf.is_link_open():
            scf.close_link()
        elif t.is_alive():  # still connecting: end it, or it opens later behind a retry's back
            scf.cf.close_link()
        why = _short(str(err[0])) if err else f"{NO_ANSWER} within {timeout_s:g} s"
        raise LinkError(f"{cfg.id} ({cfg.uri}): {why}")
    types, problems = param_check(scf.cf, cfg.params)
    if problems:
        scf.close_link()  # on the ground: nothing flies with a parameter it does not have
        raise LinkError(f"{cfg.id} ({cfg.uri}): firmware parameters: " + "; ".join(problems))
    return DroneLink(cfg, scf.cf, scf.close_link, types)


# Links opened at once, and what each one opened alongside the others adds to a link's timeout.
# A connect is a few hundred packets answered in turn (the TOCs' info and CRCs, the memories,
# then every parameter's value) on cflib's threads, three per link, all in this process.
# Measured on 2 cores (one simulated fleet, cflib's udp driver, cached TOCs): one link 0.14 s;
# 10 at once 0.7 s each; 30 at once 3.4 s each; 30 in batches of 15, 1.7 s each and 3.5 s in
# all. Beyond about 15 at once a link only waits longer and the team is no sooner up; and while
# the team's other processes start (twenty agents compiling their planners on the same cores)
# each link's share of the CPU shrinks with every link opened beside it: the timeout grows by
# `LINK_S_PER_PEER` per link opened alongside (about five times the unloaded figure).
CONNECT_AT_ONCE = 15
NO_ANSWER = "no answer"  # a link's timeout, the failure `connect_fleet` tries once more
LINK_S_PER_PEER = 0.5


def team_link_timeout_s(
    link_timeout_s: float, n_links: int, at_once: int = CONNECT_AT_ONCE
) -> float:
    """One link's timeout [s] when ``n_links`` are opened ``at_once`` at a time: the fleet's
    ``link_timeout_s`` (a first connect that fetches the whole tables) plus `LINK_S_PER_PEER`
    for every other link opened alongside it."""
    peers = max(0, min(n_links, at_once) - 1)
    return link_timeout_s + LINK_S_PER_PEER * peers


def connect_fleet(
    fleet: Fleet,
    factory: LinkFactory,
    *,
    allow_partial: bool,
    at_once: int = CONNECT_AT_ONCE,
    link_timeout_s: float | None = None,
    retry: bool = True,
) -> tuple[dict[str, DroneLink], dict[str, str]]:
    """Open every enabled drone in parallel, ``at_once`` links at a time (`CONNECT_AT_ONCE`),
    each within `team_link_timeout_s` from its own start (``link_timeout_s``, by default the
    fleet's, grown for the links opened alongside it).

    A link that timed out is tried once more after all the others (``retry``): one batch may
    have opened while the team's other processes started and the machine had no time for it
    (thirty agents compiling their planners on 2 cores starved every link of the first batch
    past 17 s in `coordinator launch crossing-30 --sitl`).

    Returns ``(links, failures)`` (failures: drone -> why). When a drone fails and
    ``allow_partial`` is False, every link opened so far is closed (the drones are on the
    ground) and `LinkError` names the failures.
    """
    if at_once < 1:
        raise ValueError(f"connect_fleet: at_once must be >= 1, got {at_once!r}")
    links: dict[str, DroneLink] = {}
    failures: dict[str, str] = {}
    lock = threading.Lock()
    queue = list(reversed(fleet.enabled))
    base_s = fleet.safety.link_timeout_s if link_timeout_s is None else link_timeout_s
    timeout_s = team_link_timeout_s(base_s, len(queue), at_once)
    tries = dict.fromkeys((d.id for d in fleet.enabled), 0)

    def worker() -> None:
        while True:
            with lock:
                if not queue:
                    return
                cfg = queue.pop()
                tries[cfg.id] += 1
            try:
                link = factory(cfg, timeout_s)
            except Exception as e:  # any failure of one link is reported by id, never swallowed
                with lock:
                    if retry and tries[cfg.id] == 1 and NO_ANSWER in str(e):
                        log.warning("%s: %s; trying it again after the others", cfg.id, e)
                        queue.insert(0, cfg)  # popped from the end: after every other
                    else:
                        failures[cfg.id] = str(e)
                continue
            with lock:
                links[cfg.id] = link

    n = min(at_once, len(queue))
    threads = [threading.Thread(target=worker, name=f"connect-{i}", daemon=True) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if failures and not allow_partial:
        close_links(links.values())
        raise LinkError(
            "could not connect " + "; ".join(f"{k}: {v}" for k, v in sorted(failures.items()))
        )
    return links, failures
