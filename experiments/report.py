"""The experiments' outputs: CSV files, the Markdown tables, and docs/results.md."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

from experiments.common import Result, RunConfig

RESULTS_MD = Path(__file__).resolve().parents[1] / "docs" / "results.md"


def write_csv(res: Result, cfg: RunConfig) -> Path:
    cfg.out.mkdir(parents=True, exist_ok=True)
    path = cfg.out / f"{res.name}.csv"
    keys = list(dict.fromkeys(k for r in res.rows for k in r))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in res.rows:
            w.writerow({k: json.dumps(v) if isinstance(v, list) else v for k, v in r.items()})
    return path


def format_result(res: Result) -> str:
    def cell(v):
        if isinstance(v, float):
            return f"{v:.3f}"
        return "-" if v is None else str(v)

    lines = [
        f"## {res.name}: {res.title}",
        "",
        "| " + " | ".join(res.columns) + " |",
        "|" + "---|" * len(res.columns),
    ]
    for r in res.rows:
        lines.append("| " + " | ".join(cell(r.get(c)) for c in res.columns) + " |")
    lines += ["", "| claim | paper | ours | holds |", "|---|---|---|---|"]
    for c in res.claims:
        holds = "yes" if c.holds else ("no" if c.kind == "ours" else "**no**")
        lines.append(f"| {c.text} | {c.paper} | {c.ours} | {holds} |")
    return "\n".join(lines)


def update_results_md(res: Result, cfg: RunConfig) -> None:
    """Rewrite this experiment's section of docs/results.md (between its markers)."""
    text = RESULTS_MD.read_text() if RESULTS_MD.exists() else "# Results\n"
    body = (
        f"<!-- {res.name} -->\n{format_result(res)}\n\n"
        f"Seeds 0-{cfg.seeds - 1}; {res.seconds:.0f} s; `python -m experiments run {res.name}`; "
        f"CSV and plot: `experiments/out/{res.name}.csv`, `.png`.\n<!-- /{res.name} -->"
    )
    pattern = re.compile(rf"<!-- {re.escape(res.name)} -->.*?<!-- /{re.escape(res.name)} -->", re.S)
    text = (
        pattern.sub(lambda _: body, text)
        if pattern.search(text)
        else text.rstrip() + "\n\n" + body + "\n"
    )
    RESULTS_MD.write_text(text)
