# A check split for the standstill failure (round 2, session 6): 2 hdl64 sequences of the
# standstill family (the ego waits throughout) on new seeds, used to diagnose the false moving
# points on a stationary bus beside the ego and to choose between stage-h epochs. It was made
# with the generator of commit bd32ab0, before sim/traffic.py queue_beside existed; today's
# generator adds queueing vehicles to these scenes, so rerunning this plan makes other scenes.
#   python -m motionbev_core.training.simdata config/train/sim-check-standstill.yaml out/check
pose_source: kiss-icp
splits:
  diag:
    seed: 4000
    sequences: 2
    frames: 30
    families: {standstill: 1.0}
    sensors: {hdl64: 1.0}
