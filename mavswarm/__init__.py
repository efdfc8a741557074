"""mavswarm: fly drone swarms through MAVLink.

Task assignment (policy networks trained with REINFORCE) and path planning (wavefront and
potential field with adaptive Huber delta) after Ganesan et al., "Agent-oriented task
assignment and path planning for drone swarms" (NYU), on top of a sans-IO MAVLink core.
"""

from mavswarm.errors import InputError, MavswarmError

__all__ = ["InputError", "MavswarmError", "__version__"]
__version__ = "0.1.0"
