"""A recording exported to tidy CSV tables and to a ROS 2 bag, read back and checked against the
MCAP it came from (a short real run: the world and two agents as processes, the real recorder,
the real rosbags reader)."""

import csv
import subprocess
import time

import numpy as np
import pytest

from bus_schemas import keys
from bus_schemas.messages import AgentStatus, Plan, WorldMap, WorldState, decode
from coordinator.export import ExportError, export_csv, export_rosbag2
from coordinator.ops import build_command
from coordinator.record import Recorder, RecordingError
from coordinator.team import Team
from runtime.session import BusConfig
from tests.support.clis import console


def read_raw(path):
    from mcap.reader import make_reader

    out = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append(message)
    return out


@pytest.fixture
def recording(bus, tmp_path):
    path = tmp_path / "run.mcap"
    with bus.client() as session:
        rec = Recorder(session, path)
        bus.world("swap-gap", "--steps", "30")
        bus.agent("cf1", "swap-gap")
        bus.agent("cf2", "swap-gap")
        team = Team(session, BusConfig(connect=(bus.endpoint,)))
        team.wait_until(lambda s: s["cf1"].state == "planning", timeout_s=60, period_s=0.1)
        team.send(build_command("set-beta", "cf1", beta=0.5))
        assert bus.procs["world"].wait(timeout=60) == 0, bus.logs()
        time.sleep(0.3)
        session.put(keys.WORLD_STATE, b"\x81\xa1vjunk")  # recorded, does not decode
        time.sleep(0.3)
        rec.close()
    return path


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_the_csv_tables_hold_every_message_with_its_time(recording, tmp_path):
    raw = read_raw(recording)
    out = tmp_path / "tables"
    result = export_csv(recording, out)
    assert sorted(p.name for p in out.iterdir()) == [
        "commands.csv",
        "crazyflies.csv",
        "plans.csv",
        "poses.csv",
        "statuses.csv",
    ]
    assert result.skipped == {keys.WORLD_STATE: 1}, "the junk state is counted, not exported"

    states = [decode(m.data, WorldState, key="k") for m in raw[keys.WORLD_STATE][:-1]]
    poses = rows(out / "poses.csv")
    assert len(poses) == result.counts["poses"] == 2 * len(states)
    first = min(m.log_time for msgs in raw.values() for m in msgs)
    for row, (st, m) in zip(poses[::2], zip(states, raw[keys.WORLD_STATE], strict=False),
                            strict=True):  # fmt: skip
        d = st.drones[0]
        assert (row["id"], int(row["tick"]), int(row["log_time_ns"])) == (d.id, st.tick, m.log_time)
        assert float(row["t_s"]) == pytest.approx((m.log_time - first) / 1e9, abs=1e-6)
        assert [float(row[c]) for c in ("x_m", "y_m", "z_m")] == pytest.approx(d.position)

    plans = [decode(m.data, Plan, key="k") for m in raw["ibr/agent/cf1/plan"]]
    cf1 = [r for r in rows(out / "plans.csv") if r["agent"] == "cf1"]
    assert len(cf1) == 20 * len(plans), "a row per step of every plan (H = 20)"
    last = plans[-1]
    steps = [r for r in cf1 if int(r["seq"]) == last.seq]
    got = np.array([[float(r[c]) for c in ("x_m", "y_m", "z_m")] for r in steps])
    assert got == pytest.approx(last.positions.to_numpy("p", (20, 3)))
    assert [int(r["step"]) for r in steps] == list(range(20))

    (cmd,) = rows(out / "commands.csv")
    assert (cmd["kind"], cmd["target"], float(cmd["beta"])) == ("set-beta", "cf1", 0.5)
    assert int(cmd["log_time_ns"]) == raw[keys.COMMAND_LOG][0].log_time
    statuses = rows(out / "statuses.csv")
    n_status = len(raw["ibr/agent/cf1/status"]) + len(raw["ibr/agent/cf2/status"])
    assert len(statuses) == n_status > 0
    st = decode(raw["ibr/agent/cf2/status"][-1].data, AgentStatus, key="k")
    mine = [r for r in statuses if r["agent"] == "cf2"][-1]
    assert (mine["state"], float(mine["beta"]), mine["prior_id"]) == (
        st.state,
        st.beta,
        st.prior_id,
    )


def test_the_bag_holds_poses_paths_and_obstacles_in_standard_types(recording, tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    raw = read_raw(recording)
    world = decode(raw[keys.WORLD_MAP][0].data, WorldMap, key="k")
    states = [decode(m.data, WorldState, key="k") for m in raw[keys.WORLD_STATE][:-1]]
    out = tmp_path / "bag"
    cli = subprocess.run(
        [*console("coordinator", "coordinator.cli"), "export", str(recording), "--to", "rosbag2",
         str(out)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert cli.returncode == 0, cli.stderr
    assert f"rosbag2 written to {out}" in cli.stdout
    assert f"skipped 1 message(s) on {keys.WORLD_STATE}" in cli.stderr
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(out) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {
            "/ibr/obstacles": "visualization_msgs/msg/MarkerArray",
            "/ibr/cf1/pose": "geometry_msgs/msg/PoseStamped",
            "/ibr/cf2/pose": "geometry_msgs/msg/PoseStamped",
            "/ibr/cf1/plan": "nav_msgs/msg/Path",
            "/ibr/cf2/plan": "nav_msgs/msg/Path",
        }
        got: dict[str, list] = {}
        for conn, t_ns, data in reader.messages():
            got.setdefault(conn.topic, []).append((t_ns, store.deserialize_cdr(data, conn.msgtype)))
    counts = {k: len(v) for k, v in got.items()}
    assert f"/ibr/cf1/pose {counts['/ibr/cf1/pose']}" in cli.stdout
    assert len(got["/ibr/cf1/pose"]) == len(states)
    t_ns, pose = got["/ibr/cf2/pose"][-1]
    want = next(d for d in states[-1].drones if d.id == "cf2").position
    p = pose.pose.position
    assert [p.x, p.y, p.z] == pytest.approx(want)
    assert pose.header.frame_id == "world"
    assert pose.header.stamp.sec * 1_000_000_000 + pose.header.stamp.nanosec == t_ns

    plans = [decode(m.data, Plan, key="k") for m in raw["ibr/agent/cf1/plan"]]
    assert len(got["/ibr/cf1/plan"]) == len(plans)
    _, path = got["/ibr/cf1/plan"][-1]
    pts = np.array([[q.pose.position.x, q.pose.position.y, q.pose.position.z] for q in path.poses])
    assert pts == pytest.approx(plans[-1].positions.to_numpy("p", (20, 3)))

    ((_, obstacles),) = got["/ibr/obstacles"]
    spheres = np.asarray(world.spheres, dtype=float).reshape(-1, 4)
    n_spheres, n_boxes = len(spheres), len(np.asarray(world.boxes).reshape(-1, 6))
    kinds = [m.type for m in obstacles.markers]
    assert kinds == [2] * n_spheres + [1] * n_boxes + [1], "spheres, boxes, then the bounds"
    if n_spheres:
        s = obstacles.markers[0]
        assert s.scale.x == pytest.approx(2 * spheres[0, 3])


def test_an_export_never_overwrites_and_names_a_bad_recording(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(RecordingError, match=r"junk\.mcap: not an MCAP recording"):
        export_csv(junk, tmp_path / "out")
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "keep.txt").write_text("mine")
    with pytest.raises(ExportError, match="not an empty folder"):
        export_csv(junk, busy)
    with pytest.raises(ExportError, match="exists"):
        export_rosbag2(junk, busy)
    assert (busy / "keep.txt").read_text() == "mine"
    with pytest.raises(ExportError, match="does not exist"):
        export_csv(junk, tmp_path / "no" / "such")


def test_the_export_command_refuses_a_bad_recording_with_exit_2(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x00" * 64)
    out = subprocess.run(
        [*console("coordinator", "coordinator.cli"), "export", str(junk), str(tmp_path / "t")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 2 and "not an MCAP recording" in out.stderr
    assert not (tmp_path / "t").exists()
