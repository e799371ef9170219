"""Live operation: the controllers of pbrlab against a reactor over OPC UA, and a virtual reactor to test them on.

The runtime (:mod:`pbrlab.live.runtime`) knows the plant only through a transport
(:mod:`pbrlab.live.transport`); the virtual reactor (:mod:`pbrlab.live.server`) is one plant it can talk to.
"""
