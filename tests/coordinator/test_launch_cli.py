"""`coordinator launch --in-process`, run as a real subprocess."""

import json
import os
import signal
import subprocess
import time

import pytest

from tests.support.clis import console


def coordinator_cmd():
    return console("coordinator", "coordinator.cli")


def run(*args, timeout=300):
    return subprocess.run(
        [*coordinator_cmd(), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
    )


SWAP_GAP_SAMPLES = "200"  # per update and agent: informed cf1 and uniform cf2 take turns


@pytest.fixture(scope="module")
def swap_gap():
    out = run(
        "launch", "swap-gap", "--in-process", "--json", "--samples", SWAP_GAP_SAMPLES, "--seed", "0"
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_swap_gap_brings_both_drones_to_their_goals_without_collision(swap_gap):
    assert swap_gap["success"] is True
    assert swap_gap["collisions_total"] == 0
    assert [a["id"] for a in swap_gap["agents"]] == ["cf1", "cf2"]
    for a in swap_gap["agents"]:
        assert a["reached_goal"] and a["collisions"] == 0
        assert a["min_clearance_m"] > 0
        assert a["num_samples"] == int(SWAP_GAP_SAMPLES)
    # They really swapped: each ends near the other's start, through the wall at x = 4.
    cf1, cf2 = (a["positions"] for a in swap_gap["agents"])
    assert cf1[0][0] < 2 and cf1[-1][0] > 6 and cf2[0][0] > 6 and cf2[-1][0] < 2


def test_json_summary_has_the_documented_keys(swap_gap):
    s = swap_gap
    assert {"scenario", "mode", "steps", "success", "collisions_total", "agents"} <= set(s)
    assert s["scenario"] == "swap-gap" and s["mode"] == "in-process"
    for a in s["agents"]:
        assert {
            "id",
            "prior",
            "beta",
            "reached_goal",
            "collisions",
            "min_clearance_m",
            "utility",
            "positions",
        } <= set(a)
        assert len(a["positions"]) == s["steps"] + 1 and all(len(p) == 3 for p in a["positions"])
        assert a["beta"] == 0.1
    assert s["agents"][0]["prior"] == "informed:sigma=0.5"
    assert s["agents"][1]["prior"] == "uniform:half_width=1,eps=0"


def test_same_seed_same_run_and_overrides_apply():
    args = ("launch", "env1", "--in-process", "--json", "--samples", "20", "--steps", "15")
    a = json.loads(run(*args, "--seed", "3").stdout)
    b = json.loads(run(*args, "--seed", "3").stdout)
    c = json.loads(
        run(*args, "--seed", "4", "--order", "simultaneous", "--prior", "gaussian:sigma=0.5").stdout
    )
    assert a["agents"][0]["positions"] == b["agents"][0]["positions"]
    assert a["agents"][0]["positions"] != c["agents"][0]["positions"]
    assert a["steps"] == 15 and c["order"] == "simultaneous"
    assert c["agents"][0]["prior"] == "gaussian:sigma=0.5,eps=0"


def test_human_summary_and_plot(tmp_path):
    png = tmp_path / "swap.png"
    out = run(
        "launch", "passage", "--in-process", "--steps", "10", "--samples", "50", "--plot", str(png)
    )
    assert out.returncode == 0, out.stderr
    assert "agent" in out.stdout and "min_clear" in out.stdout
    for i in range(1, 6):
        assert f"cf{i}" in out.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["launch", "env9", "--in-process"], "unknown scenario 'env9'"),
        (["launch", "nowhere/x.toml", "--in-process"], "nowhere/x.toml: cannot read scenario file"),
        (
            ["launch", "env1", "--in-process", "--prior", "gaussian:sigma=-1"],
            "--prior: prior spec 'gaussian:sigma=-1'",
        ),
        (
            ["launch", "env1", "--in-process", "--samples", "0"],
            "--samples must be in 1..1000000, got 0",
        ),
        (
            ["launch", "env1", "--in-process", "--seed", "-2"],
            "--seed must be in 0..9223372036854775807, got -2",
        ),
        (
            ["launch", "env1", "--in-process", "--plot", "no/such/dir/x.png"],
            "--plot: folder 'no/such/dir' does not exist",
        ),
        (["launch", "env1", "--order", "sequential"], "--order sequential needs --in-process"),
        (
            ["launch", "env1", "--in-process", "--lockstep"],
            "--lockstep selects the distributed world's clock",
        ),
        (
            ["launch", "env1", "--in-process", "--order", "random"],
            "--order must be one of sequential, simultaneous, got 'random'",
        ),
        (["launch", "env1", "--in-process", "--samples", "many"], "Error parsing --samples"),
        (["launch", "env1", "--in-process", "--run-dir", "x"], "--run-dir keeps the files of a"),
        (["launch", "env1", "--run-dir", "README.md"], "--run-dir: 'README.md' is a file"),
        (["launch", "env1", "--sitl-mocap=--mocap-dropout 0.2"], "add --sitl"),
        (
            ["launch", "env1", "--sitl", "--sitl-mocap=--rate 300"],
            "--sitl-mocap takes sim_crazyflie's --mocap-* flags (not --mocap-port), got '--rate'",
        ),
        (["launch", "env1", "--agent-nice", "20"], "--agent-nice must be within 0..19, got 20"),
        (["launch", "env1", "--in-process", "--agent-nice", "5"], "drop --in-process"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(args, message):
    out = run(*args, timeout=60)
    assert out.returncode == 2
    assert message in out.stderr
    assert "Traceback" not in out.stderr


def test_bad_scenario_file_names_file_and_field(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'name = "x"\n[world]\nbounds_min = [0, 0, 0]\nbounds_max = [1, 1, 1]\n'
        '[[agents]]\nid = "cf1"\nstart = [0.5, 0.5, 0.5]\ngoal = [0.5, 0.5, "up"]\n'
    )
    out = run("launch", str(bad), "--in-process", timeout=60)
    assert out.returncode == 2
    assert f"{bad}: agents[0].goal[2]: Expected `float`, got `str`" in out.stderr


def test_ctrl_c_stops_a_run_cleanly():
    proc = subprocess.Popen(
        [*coordinator_cmd(), "launch", "env3-team", "--in-process", "--samples", "200000"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        stdin=subprocess.DEVNULL,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    time.sleep(3.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=10)
    assert proc.returncode == 130, err
    assert "interrupted after" in err and "Traceback" not in err


def test_scenarios_lists_every_shipped_scenario():
    out = run("scenarios", timeout=60)
    assert out.returncode == 0
    for name in ("train", "env1", "env3-team", "swap-gap", "passage"):
        assert name in out.stdout


@pytest.mark.parametrize(
    ("flags", "module", "extra"),
    [(["--sitl"], "cflib", "deploy"), (["--view-save", "run.rrd"], "rerun", "view")],
)
def test_a_missing_extra_is_named_before_anything_starts(monkeypatch, capsys, flags, module, extra):
    import importlib.util

    from coordinator import cli

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == module else real(name, *a)
    )
    monkeypatch.setattr(cli, "run_distributed", lambda *a: pytest.fail("the run started"))
    assert cli.main(["launch", "swap-gap", *flags]) == 2
    assert f"needs {module}: pip install -e '.[{extra}]'" in capsys.readouterr().err
