"""The beacon program: one target of the group.

A beacon moves (:mod:`beacon.motion`: static, or constant velocity for the group drift
of the paper's Fig. 7) and produces RSSI readings through a small source interface
(:mod:`beacon.rssi_source`): simulated from the radio model of eq. (4) and the drone's
true pose, or read as text lines from a real radio. Its node publishes the readings over
Zenoh. The pure parts (motion, sources) know nothing of Zenoh, files or clocks.
"""
