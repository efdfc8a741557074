"""Path planning: the paper's Wavefront and Potential Field planners, and an improved planner.

Reference: Ganesan et al., "agent-oriented task assignment and path planning for drone swarms"
(NYU), section "Path Planning". Prose, choices and measured numbers: ``docs/planning.md``.

Modules: :mod:`costs` (the per-coordinate losses), :mod:`delta` (adaptive Huber delta),
:mod:`wavefront` (grid BFS planner), :mod:`potential` (vectorised potential-field step),
:mod:`improved` (navigation-function planner with a safety filter), :mod:`scenarios` (seeded
paper-like worlds), :mod:`order` (PoI split/order and the lower bound, on the routing library
:mod:`mavswarm.routing`), :mod:`kinematic` (the planners flown closed-loop in a kinematic
discrete-time simulation; not the MAVLink SITL stub, which is the top-level ``sim`` package),
:mod:`limits` (the sizes the planners support, checked before any work).
"""
