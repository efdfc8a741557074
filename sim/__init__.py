"""mavswarm-sim: a lightweight SITL stub that runs a whole swarm of ArduCopter-like and
PX4-like multicopters in one Python process, speaking MAVLink over loopback UDP.

See ``docs/sim.md``. Entry points: :func:`sim.cli.main` (``mavswarm-sim``, ``python -m sim``),
:class:`sim.swarm.Swarm` (the IO-free simulation), :class:`sim.server.SimServer` (UDP),
:func:`sim.log.read_log` (flight logs).
"""
