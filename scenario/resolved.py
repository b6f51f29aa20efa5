"""A scenario as a TOML file that `load_scenario` reads back to the same scenario: how the
launcher hands the world the scenario it resolved (overrides applied), whole, so that the
overrides are applied in one place and the world does not resolve it again.

Every agent's values are written out (beta, prior, samples, budget), so the file does not rely
on the planner's defaults; floats are written as ``repr`` writes them, which reads back to the
same float.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from scenario.files import Scenario


def _value(v: Any) -> str:
    """One TOML value: a bool, an int, a float (``inf`` and ``nan`` included), a string, or an
    array of those."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    return "[" + ", ".join(_value(x) for x in v) + "]"


def _vec(a: Any) -> list[float]:
    return [float(x) for x in a]


def _table(name: str, fields: dict[str, Any]) -> list[str]:
    return [name, *(f"{k} = {_value(v)}" for k, v in fields.items() if v is not None), ""]


def scenario_toml(s: Scenario) -> str:
    """The TOML text of ``s``, as docs/scenarios.md describes the format."""
    o, lim, ep, w = s.obstacles, s.limits, s.episode, s.weights
    lines = [f"name = {_value(s.name)}", f"description = {_value(s.description)}", ""]
    lines += _table(
        "[world]",
        {
            "bounds_min": _vec(o.bounds[:3]),
            "bounds_max": _vec(o.bounds[3:]),
            "drone_radius_m": float(s.drone_radius_m),
        },
    )
    for sphere in o.spheres:
        lines += _table(
            "[[world.spheres]]", {"center": _vec(sphere[:3]), "radius": float(sphere[3])}
        )
    for box in o.boxes:
        lines += _table("[[world.boxes]]", {"min": _vec(box[:3]), "max": _vec(box[3:])})
    lines += _table(
        "[planner]",
        {
            "dt_s": float(lim.dt_s),
            "speed_min_mps": float(lim.speed_min_mps),
            "speed_max_mps": float(lim.speed_max_mps),
            "horizon_steps": ep.horizon_steps,
            "steps": ep.steps,
            "ibr_rounds": ep.n_ibr,
            "updates_per_round": ep.n_up,
            "order": ep.order,
            "goal_tolerance_m": float(ep.goal_tolerance_m),
            "stop_at_goal": ep.stop_at_goal,
            "seed": ep.seed,
            "plan_fresh_ticks": ep.plan_fresh_ticks,
        },
    )
    lines += _table(
        "[utility]",
        {
            "goal_weight": float(w.goal_weight),
            "collision_weight": float(w.collision_weight),
            "safety_radius_m": float(w.safety_radius_m),
            "separation_m": float(w.separation_m),
        },
    )
    for a in s.agents:
        lines += _table(
            "[[agents]]",
            {
                "id": a.id,
                "start": _vec(a.start),
                "goal": _vec(a.goal),
                "beta": float(a.beta),
                "kl_budget_bits": None if a.kl_budget_bits is None else float(a.kl_budget_bits),
                "prior": str(a.prior),
                "num_samples": a.num_samples,
                "group": a.group,
            },
        )
    return "\n".join(lines)


def write_scenario(s: Scenario, path: Path) -> Path:
    """Write ``s`` to ``path`` (a ``.toml`` file); `load_scenario(path)` gives ``s`` back."""
    path.write_text(scenario_toml(s))
    return path
