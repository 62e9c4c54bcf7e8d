"""Stand-ins for the hardware that speak the real protocols.

Owns the simulated user head motion, the five-marker glasses constellation with noise and
occlusion, and a DTrack sender over real UDP (built on the `drivers` encoder), so the rig runs
on a laptop without a tracker.
"""
