"""The world map on the bus, built from a scenario by the world process."""

from __future__ import annotations

from bus_schemas.messages import AgentEntry, WorldMap
from scenario.files import Scenario


def world_map(scenario: Scenario, clock: str) -> WorldMap:
    """The `WorldMap` message of ``scenario`` flown with ``clock`` (``free`` or ``lockstep``)."""
    o, lim, w, ep = scenario.obstacles, scenario.limits, scenario.weights, scenario.episode
    return WorldMap(
        scenario=scenario.name,
        bounds=tuple(float(x) for x in o.bounds),
        spheres=[tuple(float(x) for x in s) for s in o.spheres],
        boxes=[tuple(float(x) for x in b) for b in o.boxes],
        drone_radius_m=scenario.drone_radius_m,
        dt_s=lim.dt_s,
        horizon_steps=ep.horizon_steps,
        speed_min_mps=lim.speed_min_mps,
        speed_max_mps=lim.speed_max_mps,
        goal_weight=w.goal_weight,
        collision_weight=w.collision_weight,
        safety_radius_m=w.safety_radius_m,
        separation_m=w.separation_m,
        steps=ep.steps,
        ibr_rounds=ep.n_ibr,
        updates_per_round=ep.n_up,
        goal_tolerance_m=ep.goal_tolerance_m,
        clock=clock,
        seed=ep.seed,
        plan_fresh_ticks=ep.plan_fresh_ticks,
        agents=[
            AgentEntry(
                id=a.id,
                start=tuple(float(x) for x in a.start),
                goal=tuple(float(x) for x in a.goal),
                beta=a.beta,
                prior=str(a.prior),
                num_samples=a.num_samples,
                group=a.group,
                kl_budget_bits=a.kl_budget_bits,
            )
            for a in scenario.agents
        ],
    )
