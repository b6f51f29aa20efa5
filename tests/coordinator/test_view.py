"""The rerun view of a live run (real world and agent processes), saved to an .rrd file and read
back with the `rerun` CLI of the installed rerun-sdk."""

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from coordinator.view import ViewError, drone_colour, drone_label, run_view
from coordinator.viewer import port_open, rerun_executable, viewer_env


def rerun_cli(*args):
    """The `rerun` CLI in the venv's bin, with its analytics off (`viewer_env`)."""
    return subprocess.run(
        [str(Path(sys.executable).parent / "rerun"), *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=viewer_env(),
        stdin=subprocess.DEVNULL,
    )


def test_a_live_run_is_logged_per_drone_and_a_lost_agent_marked(bus, tmp_path):
    bus.world("swap-gap", "--steps", "30")
    bus.agent("cf1", "swap-gap")
    bus.agent("cf2", "swap-gap")
    rrd = tmp_path / "x.rrd"
    stop = threading.Event()
    events = {}

    def operator():
        with bus.client() as s:
            bus.wait_status(lambda st: {"cf1", "cf2"} <= set(st), timeout=25)
            # A misbehaving peer: junk on a plan, a status and the world state keys.
            s.put("ibr/agent/cf1/plan", b"\x92junk")
            s.put("ibr/agent/cf9/status", b"not msgpack at all")
            s.put("ibr/agent/BAD!/plan", b"")
            time.sleep(1.0)
            bus.procs["cf2"].kill()
            events["killed"] = time.monotonic()
            time.sleep(2.0)  # the link lease is 1 s
            stop.set()

    t = threading.Thread(target=operator, daemon=True)
    with bus.client() as session:
        t.start()
        stats = run_view(session, save=rrd, spawn=False, stop=stop, duration_s=28)
    t.join(timeout=5)
    assert "killed" in events, bus.logs()
    assert stats.maps == 1 and stats.world_states > 3 and stats.plans > 4, stats
    assert stats.drones == {"cf1", "cf2"}
    assert stats.lost == {"cf2"}
    assert stats.bad_total >= 2 and "handler-error" not in stats.bad, stats.bad

    assert rrd.stat().st_size > 0
    out = rerun_cli("rrd", "verify", str(rrd))
    assert out.returncode == 0, out.stderr
    out = rerun_cli("rrd", "print", str(rrd))
    assert out.returncode == 0, out.stderr
    for path in (
        "/world/drones/cf1",
        "/world/drones/cf2",
        "/world/plans/cf1",
        "/world/plans/cf2",
        "/world/goals/cf1",
        "/world/goals/cf2",
        "/world/obstacles/boxes",
        "/world/bounds",
        "/events",
    ):
        assert f"- {path} -" in out.stdout, path
    data = rerun_cli("rrd", "print", "-vvv", str(rrd))
    assert data.returncode == 0, data.stderr
    assert "cf2 LOST" in data.stdout and "cf2 lost: its liveliness token is gone" in data.stdout


def test_agents_that_leave_after_the_episode_are_done_not_lost(bus, tmp_path):
    bus.world("swap-gap", "--steps", "6")
    bus.agent("cf1", "swap-gap", "--exit-when-done")
    bus.agent("cf2", "swap-gap", "--exit-when-done")
    rrd = tmp_path / "end.rrd"
    stop = threading.Event()

    def until_the_agents_exit():
        for a in ("cf1", "cf2"):
            bus.procs[a].wait(timeout=60)
        time.sleep(2.0)  # the link lease is 1 s: their tokens go
        stop.set()

    t = threading.Thread(target=until_the_agents_exit, daemon=True)
    with bus.client() as session:
        t.start()
        stats = run_view(session, save=rrd, spawn=False, stop=stop, duration_s=70)
    t.join(timeout=5)
    assert stats.drones == {"cf1", "cf2"} and stats.lost == set(), (stats, bus.logs())
    data = rerun_cli("rrd", "print", "-vvv", str(rrd))
    assert data.returncode == 0, data.stderr
    assert "the episode ended" in data.stdout
    for a in ("cf1", "cf2"):
        assert f"{a} left after the episode ended" in data.stdout
        assert f"{a} done" in data.stdout
    assert "LOST" not in data.stdout


def test_the_view_needs_a_sink_and_ends_after_its_duration(bus, tmp_path):
    with bus.client() as session:
        with pytest.raises(ViewError, match="nothing to show"):
            run_view(session, save=None, spawn=False, stop=threading.Event(), duration_s=1)
        t0 = time.monotonic()
        stats = run_view(
            session, save=tmp_path / "idle.rrd", spawn=False, stop=threading.Event(), duration_s=1
        )
    assert time.monotonic() - t0 < 3.0
    assert stats.maps == 0 and stats.world_states == 0 and stats.bad_total == 0
    assert rerun_cli("rrd", "verify", str(tmp_path / "idle.rrd")).returncode == 0


def test_spawn_reuses_a_viewer_server_already_on_the_port_and_saves_too(bus, tmp_path):
    """No display here: a `rerun --save` server stands in for the viewer on the port."""
    from tests.support.bus import free_endpoint

    port = int(free_endpoint().rsplit(":", 1)[1])
    served = tmp_path / "served.rrd"
    server = subprocess.Popen(
        [rerun_executable(), "--port", str(port), "--bind", "127.0.0.1", "--save", str(served)],
        env=viewer_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
    )
    try:
        t_end = time.monotonic() + 10
        while not port_open(port) and time.monotonic() < t_end:
            time.sleep(0.1)
        with bus.client() as session:
            run_view(
                session,
                save=tmp_path / "both.rrd",
                spawn=True,
                port=port,
                stop=threading.Event(),
                duration_s=1,
            )
        time.sleep(0.5)
    finally:
        server.terminate()
        server.wait(timeout=10)
    for f in (served, tmp_path / "both.rrd"):
        out = rerun_cli("rrd", "print", str(f))
        assert out.returncode == 0 and "/__properties" in out.stdout, (f, out.stderr)


def test_colours_and_labels_mark_prior_lost_stopped_and_flight_phase():
    from coordinator.palette import COLLIDED_COLOUR, LOST_COLOUR, PRIOR_COLOURS
    from coordinator.view import _Drone

    d = _Drone("cf1", prior_kind="informed", state="planning", alive=True)
    assert drone_colour(d) == PRIOR_COLOURS["informed"] and drone_label(d) == "cf1"
    d.prior_kind, d.state, d.phase = "gaussian", "paused", "flying"
    assert drone_colour(d) == PRIOR_COLOURS["gaussian"]
    assert drone_label(d) == "cf1 paused [cf: flying]"
    d.state = "stopped"
    assert drone_colour(d) == (*PRIOR_COLOURS["gaussian"], 90), "stopped: faded"
    d.phase = "stopped"
    assert drone_colour(d) == COLLIDED_COLOUR
    d.alive = False
    assert drone_colour(d) == LOST_COLOUR and drone_label(d).startswith("cf1 LOST")
    d.finished = True  # it left after the episode ended
    assert drone_colour(d) != LOST_COLOUR and drone_label(d).startswith("cf1 done")
    assert viewer_env({"FORCE_RERUN_ANALYTICS": "1"})["CI"] == "1"
    assert "FORCE_RERUN_ANALYTICS" not in viewer_env({"FORCE_RERUN_ANALYTICS": "1"})


def test_a_view_thread_on_the_router_session_runs_until_closed(bus, tmp_path):
    from coordinator.view import ViewThread

    with pytest.raises(ViewError):
        ViewThread(bus.router, save=None, spawn=False)
    v = ViewThread(bus.router, save=tmp_path / "t.rrd", spawn=False)
    with bus.client() as s:
        time.sleep(0.5)  # a new client learns the router's subscriptions first
        s.put("ibr/world/state", b"junk")
        time.sleep(1.0)
    stats = v.close()
    assert v.error is None and stats is not None and stats.bad_total == 1, stats
    assert rerun_cli("rrd", "verify", str(tmp_path / "t.rrd")).returncode == 0
