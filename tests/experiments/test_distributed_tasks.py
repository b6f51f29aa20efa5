"""`python -m experiments run swap-gap --distributed`: the hardware task flown as the product
flies it, one agent process per drone on the free clock, beside the in-process numbers."""

import csv
import subprocess
import sys


def test_swap_gap_flown_distributed_is_reported_beside_in_process(tmp_path):
    p = subprocess.run(
        [sys.executable, "-m", "experiments", "run", "swap-gap", "--distributed", "--quick",
         "--seeds", "2", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert p.returncode == 0, p.stdout + p.stderr
    rows = list(csv.DictReader(open(tmp_path / "swap-gap.csv")))
    assert [(r["mode"], r["seed"]) for r in rows] == [
        ("in-process", "0"), ("in-process", "1"), ("distributed", "0"), ("distributed", "1")
    ]  # fmt: skip
    for r in rows:  # every run flew: the informed drone arrived, and nothing touched
        assert float(r["cf1_time_s"]) > 0 and r["collisions"] == "0", r
    assert "distributed: the informed drone takes the gap" in p.stdout
