# Simulated data of the bundled models (simulator version 2). Make it from the repo root with
#   python -m motionbev_core.training.simdata config/train/sim-v2-data.yaml out/sim2 [--shard 0/2]
# (run the shards as parallel processes; finished sequences are skipped on a rerun).
# Families and sensors are split so that selection and test see none of the training ones:
#   train: cruise, stop_and_go, highway on hdl64, vlp16, vlp32, os1-128
#   val (model selection): the turn family
#   test (held out, reported only): the standstill and turn families (turn: other seeds than
#   val), the os1-64 sensor (never trained on), and cruise / highway on new seeds.
# Poses: KISS-ICP run on the simulated scans (poses.txt); the true ones are in poses_gt.txt.
# A split given as a merge (`NAME-glass: {<<: *NAME, glazed: true}`) plans the same sequences as
# NAME: the same seeds and scenes, with glazed vehicle windows (session 14). The splits made
# before windows were glazed say `glazed: false`, so that they are made again as they were;
# likewise `thickets: false` for the splits made before the generator had thickets (session 24:
# shrub masses of a vehicle's size from the ground up, sim/scenery.py).
pose_source: kiss-icp
splits:
  train: &train
    seed: 1000
    glazed: false
    thickets: false
    sequences: 16
    made: 9            # the bundled models were trained on these 9 (all there was time for)
    frames: 50
    families: {cruise: 0.4, stop_and_go: 0.35, highway: 0.25}
    sensors: {hdl64: 0.4, vlp16: 0.15, vlp32: 0.2, os1-128: 0.25}
  train2: &train2   # round 2b: more training scenes (new seeds), and the livox-avia pattern
    seed: 1100
    glazed: false
    thickets: false
    sequences: 40
    frames: 50
    families: {cruise: 0.4, stop_and_go: 0.35, highway: 0.25}
    sensors: {hdl64: 0.3, vlp16: 0.15, vlp32: 0.2, os1-128: 0.25, livox-avia: 0.1}
  train3: &train3   # round 2, session 6: stops with vehicles queueing in the neighbouring
    seed: 1200       # lanes (sim/traffic.py queue_beside): large shapes standing 1-4 m beside
    glazed: false
    thickets: false
    sequences: 16    # a waiting ego, which the earlier models labelled moving
    frames: 40
    families: {stop_and_go: 0.75, cruise: 0.25}
    sensors: {hdl64: 0.45, vlp16: 0.15, vlp32: 0.2, os1-128: 0.2}
  train4: &train4   # round 2, session 9: more scenes (new seeds) of today's generator
    seed: 1300
    glazed: false
    thickets: false
    sequences: 60
    frames: 40
    families: {cruise: 0.35, stop_and_go: 0.35, highway: 0.3}
    sensors: {hdl64: 0.4, vlp16: 0.1, vlp32: 0.2, os1-128: 0.2, livox-avia: 0.1}
  train5:           # round 2, session 14: new seeds, car and bus windows glazed (sim/things.py)
    seed: 1400
    thickets: false
    sequences: 24
    frames: 40
    families: {cruise: 0.45, stop_and_go: 0.4, highway: 0.15}
    sensors: {hdl64: 0.4, vlp16: 0.1, vlp32: 0.2, os1-128: 0.2, livox-avia: 0.1}
  train6:           # session 14: more glazed scenes (new seeds)
    seed: 1500
    thickets: false
    sequences: 36
    frames: 40
    families: {cruise: 0.4, stop_and_go: 0.35, highway: 0.25}
    sensors: {hdl64: 0.35, vlp16: 0.1, vlp32: 0.2, os1-128: 0.25, livox-avia: 0.1}
  val: &val
    seed: 2000
    glazed: false
    thickets: false
    sequences: 3
    made: 2
    frames: 40
    families: {turn: 1.0}
    sensors: {hdl64: 0.34, vlp32: 0.33, os1-128: 0.33}
  val2: &val2   # session 5: more selection scans (80 val frames swung too much to select on)
    seed: 2100
    glazed: false
    thickets: false
    sequences: 4
    frames: 40
    families: {turn: 1.0}
    sensors: {hdl64: 0.5, vlp16: 0.25, os1-128: 0.25}
  train-glass: {<<: *train, glazed: true}   # session 14: train .. train4 again (same seeds), windows glazed
  train2-glass: {<<: *train2, glazed: true}
  train3-glass: {<<: *train3, glazed: true}
  train4-glass: {<<: *train4, glazed: true}
  val-glass: {<<: *val, glazed: true}   # session 14: the val and val2 scenes again (same seeds), windows glazed
  val2-glass: {<<: *val2, glazed: true}
  test: &test
    seed: 3000
    glazed: false
    thickets: false
    sequences: 6
    frames: 40
    families: {standstill: 0.3, turn: 0.3, cruise: 0.15, stop_and_go: 0.1, highway: 0.15}
    sensors: {hdl64: 0.3, vlp32: 0.2, os1-128: 0.15, os1-64: 0.35}
  test2-glass:      # session 14: new test scenes, windows glazed; made, not run on any model in
    seed: 3100       # session 14 (for the next decision)
    thickets: false
    sequences: 6
    frames: 40
    families: {standstill: 0.3, turn: 0.3, cruise: 0.15, stop_and_go: 0.1, highway: 0.15}
    sensors: {hdl64: 0.3, vlp32: 0.2, os1-128: 0.15, os1-64: 0.35}
  test-glass: {<<: *test, glazed: true}   # session 14: the test split's scenes again (same seed), windows glazed
  train7:           # session 24: new seeds, glazed windows and thickets (sim/scenery.py _thicket)
    seed: 1600
    sequences: 60
    frames: 40
    families: {cruise: 0.4, stop_and_go: 0.35, highway: 0.25}
    sensors: {hdl64: 0.35, vlp16: 0.1, vlp32: 0.2, os1-128: 0.25, livox-avia: 0.1}
  test-thicket: {<<: *test, glazed: true, thickets: true}   # session 24: the test scenes, glazed, with thickets
