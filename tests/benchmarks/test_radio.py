"""The radio benchmark (benchmarks/radio.py), short: two drones sharing one simulated radio get
the extpos they ask for within its budget, every e-stop arrives, and ten hovering vehicles
keep real time."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import radio  # noqa: E402 (benchmarks/)


def test_two_drones_on_one_radio_stream_extpos_within_its_budget(tmp_path):
    radio.fill_cache(str(tmp_path))
    r = radio.radio_case(2, 1, stream_s=1.5, cache=str(tmp_path), estop_runs=2)
    (pps,) = r["packets_per_s_per_radio"]
    assert pps <= 1.05 * radio.RADIO_PACKETS_PER_S, r  # never more than the radio carries
    assert r["extpos_hz_min"] >= 50.0, r  # 2 x 100 Hz fits in 500 packets/s
    assert r["estop_last_ms"] < 1000.0, r  # every e-stop arrived (nan otherwise)
    assert r["estop_runs"] == 2 and r["estop_last_ms_max"] < 1000.0, r  # the second one too


def test_ten_hovering_vehicles_run_in_about_real_time():
    r = radio.rtf_case(10, seconds=1.5)
    assert r["airborne"] == 10, r
    assert r["rtf"] > 0.8, r  # a loaded 2-core machine still keeps up with ten
