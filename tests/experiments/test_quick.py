"""`python -m experiments run all --quick`: every experiment at a reduced size, and the direction
of each of the paper's claims."""

import pytest

from experiments.cli import EXPERIMENTS, run
from experiments.common import RunConfig

# Claims whose direction our reproduction does not show, with the reason (docs/results.md).
KNOWN_DIFFERENCES = {
    ("B2", "Env3 is hardest for both"): "normalizing by a uniform D=2000 expert hides the drop",
    ("B3", "The remaining uniform agents improve too"): "in our Env1 they lose a little",
}


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiments")
    return out, run(list(EXPERIMENTS), RunConfig(quick=True, seeds=3, out=out), update_docs=False)


def test_every_experiment_writes_its_csv_and_plot(quick_results):
    out, results = quick_results
    assert [r.name for r in results] == list(EXPERIMENTS)
    for r in results:
        assert (out / f"{r.name}.csv").stat().st_size > 0 and r.rows
        assert (out / f"{r.name}.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("name", list(EXPERIMENTS))
def test_the_papers_claims_hold_in_direction(quick_results, name):
    _, results = quick_results
    res = next(r for r in results if r.name == name)
    assert res.claims, f"{name} checks no claim"
    for c in res.claims:
        if (name, c.text) in KNOWN_DIFFERENCES or c.kind == "ours":
            continue  # ours beyond the paper are findings, reported in docs/results.md
        assert c.holds, f"{name}: {c.text}: paper {c.paper}, ours {c.ours}"


def test_quick_mode_is_quick(quick_results):
    _, results = quick_results
    assert sum(r.seconds for r in results) < 180
