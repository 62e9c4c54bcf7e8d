"""Stand-ins for the hardware that speak the real protocols.

A simulated ART DTrack controller, so the rig runs on a laptop without a tracker and every
end-to-end test has one. Pure cores, thin shells:

- :mod:`.head_motion`: the user's head (glasses body) in the room frame as ``pose(t)``: standing
  sway, scripted dodges (left/right/duck), a bounded random walk, replay of a head-pose CSV file.
- :mod:`.constellation`: the five-marker glasses layout (configurable), the tracker's view of it
  (noise, occlusion, dropouts, strays, shuffled ids) and the controller's rigid-body fit.
- :mod:`.room`: the tracker-to-room transform (Powerwall Y up, Normal Z up).
- :mod:`.tracker`: frame ``k`` -> truth + observation + DTrack :class:`~vrfighter.drivers.dtrack.Frame`
  (a pure function of ``k`` and the seed), encoded with ``vrfighter.drivers.dtrack.encode``; stream and
  replay schedules.
- :mod:`.sender`: the UDP socket (unicast or multicast) and the drift-free pacing loop.
- :mod:`.command_server`: the DTrack2 remote-command state machine and its TCP server.

The command line is ``vrfighter sim-tracker`` (``runtime/cli/cmd_sim.py``).
"""
