"""Fault injection on loopback for the robustness campaign (issue 12 §8).

- :mod:`drivers.faults.mutate`: mutated MAVLink frames (bit flips, truncation, wrong CRC, wrong
  ids, valid re-encoded frames with absurd values) made from the vehicle's real frames.
- :mod:`drivers.faults.udp`: a UDP proxy between the vehicle and the ground station with loss,
  duplication, reordering, burst outages, mutations, a vehicle clock jump, a second autopilot and
  a spoofed heartbeat; it checks every attitude target the ground station sends.
- :mod:`drivers.faults.video`: an MJPEG relay that corrupts the JPEGs or changes their size.
"""
