"""A sans-IO MAVLink core in the style of h11: state machines fed with decoded messages and time.

See ``docs/protocol-core.md`` for the contract. Reference: the MAVLink developer guide
(microservices: heartbeat, command, mission, parameter, message interval, signing).
"""
