"""The parts of a simulated vehicle's flight controller, one module per concern; combined by
:class:`sim.vehicle.Vehicle` (layout in :mod:`sim.flight.base`)."""
