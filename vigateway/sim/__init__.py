"""The simulated vehicle: a pure vehicle model and an ECU that serves it on a bus."""
