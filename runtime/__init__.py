"""What every process on the bus shares beyond the contract: the Zenoh session from the common
flags (`busconfig`, `session`), the secured bus (`security`), the process plumbing (`process`:
signals, bad-message counting, guarded receivers, command answering, the map query),
supervision by the parent (`supervision`) and the pose gate (`poses`).

It imports the contract (`bus_schemas`) and nothing else of the project's."""
