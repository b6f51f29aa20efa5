"""The per-drone agent: the planning core (`agent.planner`) and its default policies (`agent.priors`)."""
