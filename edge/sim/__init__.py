"""The simulated world (physics, docks, camera twin) and the simulated drivers."""
