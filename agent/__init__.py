"""The per-drone agent: the planning core (`agent.planner`) and its priors (`agent.priors`)."""
