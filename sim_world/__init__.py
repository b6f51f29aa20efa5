"""The world process (`sim-world`): it serves the map, keeps the clock and publishes the world
state. In ``sim`` mode it simulates the drones (single integrators applying their agents'
plans); in ``mocap`` mode it relays where the drones really are, from motion capture
(`sim_world.mocap`), and simulates nothing. Scenario files and ground truth live in `scenario`.
"""
