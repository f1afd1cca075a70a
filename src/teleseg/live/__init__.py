"""The live system: Cloud, Edge and Remote as separate processes over Eclipse Zenoh, on the wall
clock (extra ``live``).

The nodes run the same blocks as the simulator (:mod:`teleseg.protocols`, the plants, the
session pieces of :mod:`teleseg.sim.teleop`); what is live is only around them:

* :mod:`.clocksync`: the Edge's estimate of the Remote's clock (NTP-style, min round trip);
* :mod:`.planner`: synthesis on a worker thread, off the Edge's control loop;
* :mod:`.cloud`, :mod:`.edge`, :mod:`.remote`: the three nodes (``teleseg cloud|edge|remote``);
* :mod:`.report`: what the Edge sends back per letter, evaluated by the simulator's code;
* :mod:`.wirelog`: what each node sent and received, with both clocks, for a session logger;
* :mod:`.run`: ``teleseg live``, the three as processes, and what they measured;
* :mod:`.agreement`: the same sessions simulated and live, side by side.

Keys are in :mod:`teleseg.net.keys`, the Zenoh adapter in :mod:`teleseg.net.zenoh_transport`.
"""
