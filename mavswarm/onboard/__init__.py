"""The onboard bridge: one flight loop per vehicle, as it would run on a companion computer.

Modules: :mod:`~mavswarm.onboard.loop` (the per-vehicle loop: checks, take-off, hand-over,
velocity control, safety), :mod:`~mavswarm.onboard.setpoints` (the fixed-rate setpoint sender),
:mod:`~mavswarm.onboard.fly` (``mavswarm fly``), :mod:`~mavswarm.onboard.demo`
(``mavswarm demo``), the estimator, local planner and safety filter, and the swarm bus
(:mod:`~mavswarm.onboard.bus`) with its take-over rule. Nothing here imports
``sim``: the loop talks to vehicles over MAVLink only. Overview: ``docs/onboard.md``.
"""
