"""Binding agents to physical Crazyflies through cflib (issue: deploy). Nothing here yet."""
