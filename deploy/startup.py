"""Start-up that tolerates the missing: every enabled drone asked at once what it is, and a
fleet that flies without the drones that do not answer.

`start_fleet` opens every link (`deploy.link.connect_fleet`, in parallel) and then asks each
linked drone, all at once, for what a lab checks before a flight (`probe`):

- its firmware's version: the platform port's version command (crazyflie-firmware
  ``src/modules/src/platformservice.c``, ``versionCommandProcess``: ``getFirmwareVersion``
  answers the build's tag, ``V_STAG``); cflib 0.1.34 has no call for it, so the packet is sent
  here;
- its battery voltage: ``pm.vbat`` (``src/hal/src/pm_stm32f4.c``) and the radio's RSSI,
  ``radio.rssi``, from one sample of a log block;
- its link's quality: cflib's latency (the 95th percentile of its echo pings,
  ``cflib/crazyflie/link_statistics.py``, running on every open link) and, where the driver
  reports it (the radio driver, not udp), cflib's ``link_quality`` [%].

A drone is left out, with a line that says why, when its link does not open (cflib's connect is
itself a long exchange with the firmware: the TOCs' info and CRCs, the memories), or when its
battery reads below its type's critical voltage (the safety supervisor would land it at once).
A probe that gets no answer (or cannot be asked: a link without cflib's sub-objects) leaves
those answers unknown, with a warning; the drone flies. The others fly; with ``require_all``
a drone left out aborts the start-up (every link closed) instead. `Startup.left_out_rows`
gives the flight summary and the deploy status their rows for the drones left out.

`radio_lines` groups the drones by radio (`runtime.radio.radio_of`) and sets each radio's
packet budget against what its drones will need (`deploy.budget.radio_budget`).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from deploy.budget import RadioBudget, radio_budget
from deploy.fleet import DroneConfig, Fleet
from deploy.link import DroneLink, LinkError, LinkFactory, close_links, connect_fleet
from runtime.radio import radio_of

log = logging.getLogger("deploy")

PORT_PLATFORM, VERSION_CHANNEL, GET_FIRMWARE_VERSION = 0xD, 1, 1  # platformservice.c
PROBE_TIMEOUT_S = 2.0  # each drone's answers, once its link is open
MOCAP_HZ = 100.0  # the world's default pose rate (`sim-world --state-rate-hz`)
LEFT_OUT = "left-out"  # the phase of a drone left out at start, in the summary and the status


class StartupError(LinkError):
    """Raised when ``require_all`` is set and a drone is left out; names each and why."""


@dataclass(frozen=True)
class DroneAnswer:
    """One drone's answer at start (``None``: it did not say).

    Attributes:
        id, uri, radio: the drone, its link and the radio it goes through (`radio_of`).
        connect_s: how long its link took to open, or to fail [s].
        why: why it is left out ('' when it flies).
        firmware: the firmware's version tag.
        battery_v: ``pm.vbat`` [V].
        rssi: ``radio.rssi`` (the firmware's, as its log gives it).
        latency_ms: cflib's link latency (95th percentile of its echo pings) [ms].
        link_quality_pct: the radio driver's link quality [%] (no other driver reports one).
    """

    id: str
    uri: str
    radio: str
    connect_s: float
    why: str = ""
    firmware: str | None = None
    battery_v: float | None = None
    rssi: float | None = None
    latency_ms: float | None = None
    link_quality_pct: float | None = None

    @property
    def flies(self) -> bool:
        return not self.why

    def describe(self) -> str:
        """One line for people: what the drone answered, or why it is left out."""
        head = f"  {self.id:<8} {self.uri:<32}"
        if self.why:
            return f"{head} FAILED after {self.connect_s:.1f} s: {self.why}"
        return f"{head} ok ({self.connect_s:.1f} s), {self.answers()}"

    def answers(self) -> str:
        def num(v: float | None, fmt: str) -> str:
            return "?" if v is None else format(v, fmt)

        quality = (
            "" if self.link_quality_pct is None else f", quality {self.link_quality_pct:.0f} %"
        )
        return (
            f"radio {self.radio}, firmware {self.firmware or '?'}, "
            f"battery {num(self.battery_v, '.2f')} V, link latency {num(self.latency_ms, '.0f')} "
            f"ms{quality}, rssi {num(self.rssi, '.0f')}"
        )


@dataclass
class Startup:
    """The links that opened and passed, and every enabled drone's answer (in fleet order)."""

    links: dict[str, DroneLink]
    answers: dict[str, DroneAnswer]

    @property
    def left_out(self) -> dict[str, str]:
        """Drone -> why it is left out."""
        return {k: a.why for k, a in self.answers.items() if not a.flies}

    def left_out_rows(self) -> dict[str, dict]:
        """Per drone left out, a flight-summary row (`FlownDrone.summary_row`'s keys)."""
        return {
            k: {
                "took_off": False,
                "landed": False,
                "final_phase": LEFT_OUT,
                "reason": f"left out at start: {why}",
                "setpoint_rate_hz": 0.0,
                "max_tracking_error_m": 0.0,
                "airborne_ticks": None,
                "rejected_poses": 0,
                "refused_plans": 0,
                "dropped_plans": 0,
                "reacquired_tracks": 0,
                "error": "",
                "refused": f"left out at start: {why}",
            }
            for k, why in self.left_out.items()
        }

    def status_rows(self) -> list[dict]:
        """Per drone left out, a deploy-status row (`DroneTelemetry`'s fields)."""
        return [
            {"id": k, "phase": LEFT_OUT, "action": "-", "reason": f"left out at start: {why}"}
            for k, why in self.left_out.items()
        ]


def start_fleet(
    fleet: Fleet,
    factory: LinkFactory,
    *,
    require_all: bool,
    link_timeout_s: float | None = None,
    probe_timeout_s: float = PROBE_TIMEOUT_S,
    probe_fn: Callable[[DroneLink, float], dict] | None = None,
) -> Startup:
    """Open every enabled drone's link and ask each for its answers (`probe`), all in parallel;
    blocks until every link opened or failed and every probe answered or timed out.

    A drone that fails is left out (its link, if open, is closed: it is on the ground). With
    ``require_all`` one left out closes every link and raises `StartupError` naming them.
    ``link_timeout_s`` replaces the fleet's (`connect_fleet`); ``probe_fn`` replaces `probe`
    (tests with links that are not cflib's).
    """
    times: dict[str, float] = {}

    def timed(cfg: DroneConfig, timeout_s: float) -> DroneLink:
        t0 = time.monotonic()
        try:
            return factory(cfg, timeout_s)
        finally:
            times[cfg.id] = time.monotonic() - t0

    links, failures = connect_fleet(fleet, timed, allow_partial=True, link_timeout_s=link_timeout_s)
    found = _probe_all(links, probe_fn or probe, probe_timeout_s)
    answers: dict[str, DroneAnswer] = {}
    for d in fleet.enabled:
        t = round(times.get(d.id, 0.0), 2)
        if d.id in failures:
            answers[d.id] = DroneAnswer(d.id, d.uri, radio_of(d.uri), t, why=failures[d.id])
            continue
        got = found[d.id]
        why = _battery_problem(d, got.get("battery_v"))
        answers[d.id] = DroneAnswer(d.id, d.uri, radio_of(d.uri), t, why=why, **got)
    out = Startup(links, answers)
    close_links([links.pop(k) for k in out.left_out if k in links])
    if require_all and out.left_out:
        close_links(links.values())
        raise StartupError(
            "--require-all: left out " + "; ".join(f"{k}: {why}" for k, why in out.left_out.items())
        )
    for k, why in out.left_out.items():
        log.warning("%s: left out at start: %s", k, why)
    return out


def _battery_problem(d: DroneConfig, battery_v: float | None) -> str:
    if battery_v is not None and battery_v < d.battery_critical_v:
        return (
            f"battery {battery_v:.2f} V, below its type's critical {d.battery_critical_v:g} V "
            "(it would land at once): charge or swap it"
        )
    if battery_v is not None and battery_v < d.battery_warning_v:
        log.warning(
            "%s: battery %.2f V, below its type's warning %g V",
            d.id,
            battery_v,
            d.battery_warning_v,
        )
    return ""


def _probe_all(
    links: dict[str, DroneLink], fn: Callable[[DroneLink, float], dict], timeout_s: float
) -> dict[str, dict]:
    """Every link's `probe` on a thread of its own; a probe that raises or gets no answer leaves
    that drone's answers unknown (warned, by name)."""
    found: dict[str, dict] = {}

    def one(k: str, link: DroneLink) -> None:
        try:
            found[k] = fn(link, timeout_s)
        except Exception as e:  # the link is open: the drone answered; its details are unknown
            log.warning("%s: no start-up answers (%s: %s)", k, type(e).__name__, e)
            found[k] = {}
            return
        if all(v is None for v in found[k].values()):
            log.warning("%s: no answer to the start-up probe within %g s", k, timeout_s)

    threads = [
        threading.Thread(target=one, args=(k, v), name=f"probe-{k}", daemon=True)
        for k, v in links.items()
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return found


def probe(link: DroneLink, timeout_s: float = PROBE_TIMEOUT_S) -> dict:
    """Ask one linked drone for its firmware version, battery, RSSI and link quality (module
    docstring); blocks up to about ``timeout_s``. Returns `DroneAnswer`'s fields, None for
    what it did not say."""
    from cflib.crtp.crtpstack import CRTPPacket  # the deploy extra

    cf = link.cf
    version = threading.Event()
    firmware: list[str] = []
    quality: list[float] = []

    def on_version(pk) -> None:
        data = bytes(pk.data)
        if data[:1] == bytes((GET_FIRMWARE_VERSION,)):
            firmware.append(data[1:].split(b"\0")[0].decode("ascii", "replace"))
            version.set()

    def on_quality(q: float) -> None:
        quality.append(float(q))

    cf.add_header_callback(on_version, PORT_PLATFORM, VERSION_CHANNEL)
    cf.link_statistics.link_quality_updated.add_callback(on_quality)
    try:
        pk = CRTPPacket()
        pk.set_header(PORT_PLATFORM, VERSION_CHANNEL)
        pk.data = bytes((GET_FIRMWARE_VERSION,))
        t_end = time.monotonic() + timeout_s
        cf.send_packet(pk)
        sample = _log_sample(link, ("pm.vbat", "radio.rssi"), t_end)
        version.wait(max(0.0, t_end - time.monotonic()))
        while cf.link_statistics.latency.latency <= 0 and time.monotonic() < t_end:
            time.sleep(0.02)  # cflib pings every 0.1 s from its connect on
    finally:
        cf.remove_header_callback(on_version, PORT_PLATFORM, VERSION_CHANNEL)
        cf.link_statistics.link_quality_updated.remove_callback(on_quality)
    latency = float(cf.link_statistics.latency.latency) or None
    got = {
        "firmware": firmware[0] if firmware else None,
        "battery_v": sample.get("pm.vbat"),
        "rssi": sample.get("radio.rssi"),
        "latency_ms": None if latency is None else round(latency, 1),
        "link_quality_pct": quality[-1] if quality else None,
    }
    return got


def _log_sample(link: DroneLink, names: tuple[str, ...], t_end: float) -> dict[str, float]:
    """One sample of the log variables ``names`` the firmware's table has (as its TOC types
    them), waited for until ``t_end``; {} when none came."""
    from cflib.crazyflie.log import LogConfig  # the deploy extra

    toc = link.cf.log.toc
    present = [(n, toc.get_element_by_complete_name(n)) for n in names]
    conf = LogConfig(name="ibr-startup", period_in_ms=100)
    for name, element in present:
        if element is not None:
            conf.add_variable(name, element.ctype)
    if not conf.variables:
        return {}
    got: dict[str, float] = {}
    done = threading.Event()

    def on_data(_ts, data, _conf) -> None:
        got.update({k: float(v) for k, v in data.items()})
        done.set()

    conf.data_received_cb.add_callback(on_data)
    try:
        link.cf.log.add_config(conf)
        conf.start()
    except (AttributeError, KeyError) as e:  # refused by the firmware: no sample
        log.warning("%s: no start-up log block: %s", link.cfg.id, e)
        return {}
    done.wait(max(0.0, t_end - time.monotonic()))
    link.stop_log(conf)
    return dict(got)


def radio_lines(
    drones: Iterable[DroneConfig], mocap_hz: float, setpoint_hz: float
) -> list[tuple[str, list[str], RadioBudget]]:
    """Per radio (`radio_of`, in order of first appearance): its drones and its packet budget
    against what they need (`radio_budget`)."""
    by_radio: dict[str, list[str]] = {}
    for d in drones:
        by_radio.setdefault(radio_of(d.uri), []).append(d.id)
    return [
        (radio, ids, radio_budget(len(ids), mocap_hz, setpoint_hz))
        for radio, ids in by_radio.items()
    ]


def budget_report(
    drones: Iterable[DroneConfig], mocap_hz: float, setpoint_hz: float
) -> tuple[list[str], list[str]]:
    """``(lines, warnings)``: a line per radio, and a warning per radio whose drones need more
    packets than it carries."""
    lines, warnings = [], []
    for radio, ids, b in radio_lines(drones, mocap_hz, setpoint_hz):
        lines.append(f"  radio {radio}: {b.describe(len(ids))}")
        if not b.fits:
            warnings.append(
                f"radio {radio} carries {b.budget_pps:.0f} packets/s, its {len(ids)} drones "
                f"({', '.join(ids)}) need {b.need_pps:.0f} at extpos {b.extpos_hz:.0f} Hz: "
                "fewer drones on it, or another radio"
            )
    return lines, warnings


class LinkPings:
    """cflib's link pings, four a second from one thread for every link instead of ten a second
    from a thread per link (cflib's ``Latency``, started at connect).

    Over cflib's udp driver a quiet link is kept alive by these pings only: the firmware counts
    a link gone after 1 s without a packet (its radio-activity timeout; the simulated vehicle's
    `CrtpEndpoint` resets its log blocks then, as ``log.c`` does), which a radio driver's
    polling never lets happen. Twenty links' own ping threads (a thread, an echo and a
    percentile each, 200 a second) crowded the flight's threads out of this interpreter. A
    link without cflib's statistics (a stand-in in tests) is left alone, and so is a (simulated)
    Crazyradio's: its driver polls the link all the time, and a ping on a radio that blocks
    would hold every other link's.
    """

    def __init__(self, links: Iterable[DroneLink], period_s: float = 0.25) -> None:
        self._latencies = []
        for link in links:
            stats = getattr(link.cf, "link_statistics", None)
            if stats is None or not hasattr(stats, "latency"):
                continue
            if radio_of(link.cfg.uri) != link.cfg.uri:
                continue  # a Crazyradio's link, kept alive by its driver (`DroneLink.watch`)
            stats.stop()  # cflib's own 10 Hz thread
            self._latencies.append(stats.latency)
        self.period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="link-pings", daemon=True)

    def __enter__(self) -> LinkPings:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            for latency in self._latencies:
                try:
                    latency.ping()  # a closed link's send does nothing (cflib)
                except Exception as e:  # one link's failure never stops the others' pings
                    log.debug("link ping failed: %s", e)
