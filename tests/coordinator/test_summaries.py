"""Summaries that tell the truth: what was flown, and how the run ended."""

import json
import subprocess

from tests.support.bus import child_env
from tests.support.clis import console
from tests.support.ops import coord


def cli(*args, timeout=60):
    return subprocess.run(
        [*console("coordinator", "coordinator.cli"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=child_env(),
    )


def test_a_run_record_says_what_was_flown_after_set_prior_and_set_beta(bus, tmp_path):
    bus.world("swap-gap", "--steps", "45")
    bus.agent("cf1", "swap-gap", "--exit-when-done")
    bus.agent("cf2", "swap-gap", "--exit-when-done")
    bus.wait_status(lambda s: {"cf1", "cf2"} <= set(s) and all(st.tick >= 3 for st in s.values()))
    assert coord(bus, "set-beta", "cf1", "0.3").returncode == 0
    assert coord(bus, "set-prior", "cf2", "informed:sigma=0.3").returncode == 0
    assert bus.procs["world"].wait(timeout=60) == 0, bus.logs()
    out = cli("summary", str(bus.record), "--json")
    assert out.returncode == 0, out.stderr
    s = json.loads(out.stdout)
    a = {x["id"]: x for x in s["agents"]}
    assert a["cf1"]["beta"] == 0.3 and a["cf2"]["prior"] == "informed:sigma=0.3"
    assert [c["what"] for c in a["cf1"]["changes"]] == ["beta"]
    assert a["cf1"]["changes"][0]["from"] == 0.1 and a["cf1"]["changes"][0]["to"] == 0.3
    prior_change = a["cf2"]["changes"][0]
    assert prior_change["what"] == "prior" and prior_change["to"] == "informed:sigma=0.3"
    assert prior_change["from"].startswith("uniform") and prior_change["tick"] > 0
    assert s["end_reason"] == "45 steps" or s["end_reason"] == "all drones at their goals"
    text = cli("summary", str(bus.record)).stdout
    assert f"ended: {s['end_reason']}" in text
    assert "cf1: at tick" in text and "beta 0.1 -> 0.3" in text
    out = cli("plot", str(bus.record), "--out", str(tmp_path / "run.png"))
    assert out.returncode == 0 and (tmp_path / "run.png").stat().st_size > 10_000


def test_an_estop_is_said_in_the_text_summary(bus):
    bus.world("swap-gap", "--steps", "400")
    bus.agent("cf1", "swap-gap", "--exit-when-done")
    bus.agent("cf2", "swap-gap", "--exit-when-done")
    bus.wait_status(lambda s: {"cf1", "cf2"} <= set(s) and all(st.tick >= 3 for st in s.values()))
    assert coord(bus, "estop", "--all").returncode == 0
    assert bus.procs["world"].wait(timeout=30) == 0, bus.logs()
    text = cli("summary", str(bus.record)).stdout
    assert "ended: emergency stop" in text, text


def test_summary_and_plot_refuse_what_is_not_a_run_record(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text("{not json")
    out = cli("summary", str(bad))
    assert out.returncode == 2 and "not a run record" in out.stderr
    assert "Traceback" not in out.stderr
