"""The coordinator's operator commands against a live distributed run (real processes)."""

import json
import subprocess
import time

import pytest

from agent.priors.informed import default_model_path
from tests.support.bus import child_env, free_endpoint
from tests.support.clis import console
from tests.support.ops import coord, plans_prior_ids, status_json


def test_status_lists_every_agent_with_its_fields(run):
    agents, world = status_json(run)
    assert world["scenario"] == "swap-gap" and world["clock"] == "free" and world["tick"] >= 0
    assert world["mode"] == "sim"
    assert set(agents) == {"cf1", "cf2"}
    for a in agents.values():
        assert a["alive"] is True and a["state"] == "planning"
        for key in (
            "beta",
            "prior",
            "prior_kind",
            "prior_spread_mps",
            "model_sha256",
            "goal",
            "position",
            "distance_to_goal_m",
            "plan_age_s",
            "plan_rate_hz",
            "ess",
            "bad_messages",
        ):
            assert key in a, key
        # at least a plan per world step (0.2 s), the adaptive rate's floor, less timing
        assert a["plan_rate_hz"] >= 4.5 and a["plan_age_s"] is not None and a["plan_age_s"] < 1.0
    assert agents["cf1"]["prior_kind"] == "informed" and agents["cf1"]["prior_spread_mps"] == 0.5
    assert agents["cf1"]["model_sha256"] and len(agents["cf1"]["model_sha256"]) == 64
    assert agents["cf2"]["prior_kind"] == "uniform" and agents["cf2"]["model_sha256"] is None
    table = coord(run, "status")
    assert table.returncode == 0 and "cf1" in table.stdout and "informed" in table.stdout


def test_set_prior_swaps_uniform_to_informed_and_back(run, tmp_path):
    model = tmp_path / "my-prior.onnx"
    model.write_bytes(default_model_path().read_bytes())
    out = coord(run, "set-prior", "cf2", f"informed:model={model},sigma=0.3")
    assert out.returncode == 0, out.stderr
    assert "cf2: ok: prior uniform:half_width=1,eps=0 -> informed:model=" in out.stdout
    agents, _ = status_json(run)
    assert agents["cf2"]["prior_kind"] == "informed" and agents["cf2"]["prior_spread_mps"] == 0.3
    assert (
        agents["cf2"]["model_sha256"]
        == __import__("hashlib").sha256(model.read_bytes()).hexdigest()
    )
    ids = plans_prior_ids(run, "cf2")
    assert ids and all(
        i.startswith("informed:model=") and i.endswith("sigma=0.3") for i in ids[-3:]
    )
    assert str(model) not in ids[-1], "the agent loads its own copy, not the operator's path"
    out = coord(run, "set-prior", "cf2", "uniform")
    assert out.returncode == 0 and "-> uniform:half_width=1,eps=0" in out.stdout
    assert status_json(run)[0]["cf2"]["prior_kind"] == "uniform"
    assert plans_prior_ids(run, "cf2")[-1] == "uniform:half_width=1,eps=0"


def test_corrupt_and_mismatched_models_are_refused_and_the_old_prior_kept(run, tmp_path):
    corrupt = tmp_path / "corrupt.onnx"
    corrupt.write_bytes(b"not an onnx model at all")
    out = coord(run, "set-prior", "cf2", f"informed:model={corrupt}")
    assert out.returncode == 2 and "not a valid ONNX model" in out.stderr  # refused before sending
    # A model the operator's side accepts but the agent refuses: wrong output size.
    from tests.agent.priors.test_informed import mlp_model

    wrong = mlp_model(tmp_path / "wrong.onnx", n_out=2)
    from coordinator.ops import build_command, send_command
    from runtime.session import BusConfig, open_session

    with open_session(BusConfig(connect=(run.endpoint,))) as s:
        data = wrong.read_bytes()
        import hashlib

        acks = send_command(
            s,
            build_command(
                "set-prior",
                "cf2",
                prior="informed:model=x.onnx",
                model=data,
                model_sha256=hashlib.sha256(data).hexdigest(),
            ),
        )
        assert (
            len(acks) == 1
            and not acks[0].ok
            and "expected tensor(float) of shape [batch, 3]" in acks[0].message
        )
        acks = send_command(
            s,
            build_command("set-prior", "cf2", prior="informed", model=data, model_sha256="00" * 32),
        )
        assert not acks[0].ok and "model hash mismatch" in acks[0].message
        assert acks[0].prior_id == "uniform:half_width=1,eps=0"
    before = run.status["cf2"].plan_seq
    snap = run.wait_status(lambda st: st["cf2"].plan_seq > before + 5)
    assert snap["cf2"].prior_id == "uniform:half_width=1,eps=0" and snap["cf2"].state == "planning"


def test_beta_goal_pause_resume_and_land(run):
    assert coord(run, "set-beta", "cf1", "0.3").returncode == 0
    assert coord(run, "set-goal", "cf1", "2", "2", "1").returncode == 0
    agents, _ = status_json(run)
    assert agents["cf1"]["beta"] == 0.3 and agents["cf1"]["goal"] == [2.0, 2.0, 1.0]
    out = coord(run, "set-goal", "cf1", "99", "0", "0")
    assert (
        out.returncode == 1
        and "REFUSED: goal (99.0, 0.0, 0.0) is outside the world's bounds" in out.stdout
    )
    assert coord(run, "set-beta", "cf1", "-1").returncode == 2
    assert coord(run, "pause", "cf2").returncode == 0
    time.sleep(0.5)
    a = status_json(run)[0]["cf2"]
    assert a["state"] == "paused"
    p0 = a["position"]
    time.sleep(1.0)
    assert status_json(run)[0]["cf2"]["position"] == pytest.approx(p0, abs=1e-9), (
        "a paused drone holds"
    )
    assert coord(run, "resume", "cf2").returncode == 0
    assert status_json(run)[0]["cf2"]["state"] == "planning"
    assert coord(run, "land", "--all").returncode == 0
    snap = run.wait_status(lambda s: all(st.state == "stopped" for st in s.values()), timeout=15)
    assert all(st.position[2] < 0.2 for st in snap.values()), "landed on the floor"


def test_estop_reaches_every_agent_and_the_world(run):
    t0 = time.monotonic()
    out = coord(run, "estop", "--all")
    assert out.returncode == 0, out.stdout + out.stderr
    assert {"cf1: ok: stopped", "cf2: ok: stopped", "world: ok: stopped"} <= set(
        out.stdout.splitlines()
    )
    assert run.procs["world"].wait(timeout=10) == 0
    assert time.monotonic() - t0 < 10
    assert run.read_record()["reason"] == "emergency stop"
    snap = run.wait_status(lambda s: all(st.state == "stopped" for st in s.values()), timeout=5)
    assert set(snap) == {"cf1", "cf2"}


def test_commands_to_unknown_agents_and_without_a_bus_fail_clearly(run):
    out = coord(run, "pause", "cf7")
    assert out.returncode == 1 and "agent 'cf7' is unknown or lost" in out.stderr
    out = coord(run, "pause")
    assert out.returncode == 2 and "give one AGENT or --all" in out.stderr
    out = coord(run, "pause", "bad/id")
    assert out.returncode == 2 and "is invalid" in out.stderr


def test_status_with_nothing_running_exits_nonzero_fast():
    t0 = time.monotonic()
    out = coord(None, "status", "--connect", free_endpoint())
    assert time.monotonic() - t0 < 2.0 + 1.0  # interpreter start included
    assert (
        out.returncode == 1
        and "cannot reach the bus" in out.stderr
        and "Traceback" not in out.stderr
    )


def test_a_recording_reads_back_and_plots(tmp_path):
    rec = tmp_path / "run.mcap"
    cmd = console("coordinator", "coordinator.cli")
    out = subprocess.run(
        [*cmd, "launch", "swap-gap", "--json", "--listen", free_endpoint(), "--record", str(rec)],
        capture_output=True,
        text=True,
        timeout=240,
        env=child_env(),
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["recording"]["messages"] > 100 and summary["recording"]["dropped"] == 0
    from coordinator.record import read_trajectories

    world, ids, pos = read_trajectories(rec)
    assert world is not None and world.scenario == "swap-gap" and ids == ["cf1", "cf2"]
    assert pos.shape[1:] == (2, 3) and len(pos) >= summary["steps"]
    png = tmp_path / "run.png"
    out = subprocess.run(
        [*cmd, "plot", str(rec), "--out", str(png)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert png.read_bytes()[:4] == b"\x89PNG"
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"nope")
    out = subprocess.run([*cmd, "plot", str(bad)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "not an MCAP recording" in out.stderr


def test_watch_shows_the_team_live_and_stops_on_ctrl_c(run):
    import signal

    cmd = console("coordinator", "coordinator.cli")
    p = subprocess.Popen(
        [*cmd, "watch", "--period-s", "0.5", "--connect", run.endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=child_env(),
    )
    time.sleep(3.0)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=10)
    assert p.returncode == 0, err
    assert out.count("world: swap-gap") >= 2 and "cf1" in out and "cf2" in out


def test_status_marks_a_killed_agent_lost(run):
    run.procs["cf2"].kill()
    time.sleep(1.0)
    agents, _ = status_json(run)
    assert agents["cf2"]["alive"] is False and agents["cf2"]["state"] == "lost"
    assert agents["cf1"]["alive"] is True
    out = coord(run, "pause", "cf2")
    assert out.returncode == 1 and "agent 'cf2' is unknown or lost" in out.stderr


def test_the_recorder_drops_and_counts_rather_than_block(bus, tmp_path):
    from coordinator.record import Recorder

    rec = Recorder(bus.router, tmp_path / "r.mcap", queue_size=10)
    write = rec._write
    rec._write = lambda *a: (time.sleep(0.002), write(*a))  # a slow disk
    with bus.client() as s:
        for _ in range(2000):
            s.put("ibr/world/state", b"x" * 100)
    time.sleep(0.5)
    rec.close()
    assert rec.dropped > 0 and rec.written + rec.dropped >= 1000
