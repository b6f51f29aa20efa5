"""Binding agents to physical Crazyflies through cflib: fleet files, the bridge, safety."""
