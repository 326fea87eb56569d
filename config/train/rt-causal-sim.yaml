# motionbev-rt, causal mode, stage a (round 2; bundled until session 9, now replaced by stage b2,
# rt-causal-sim-b2.yaml).
# Trained on simulator version 2 data from every sensor, on the hdl64 (paper) grid bounds, which
# the model file carries. Make the data first, from the repo root:
#   python -m motionbev_core.training.simdata config/train/sim-v2-data.yaml out/sim2
# then: motionbev train config/train/rt-causal-sim.yaml   (add --resume to continue)
# Relative paths are relative to this file.
data:
  root: ../../out/sim2
  train: [train/sequences/00, train/sequences/01, train/sequences/02, train/sequences/03, train/sequences/04, train/sequences/05, train/sequences/06, train/sequences/07, train/sequences/08]
  val: [val/sequences/00, val/sequences/01]
  cache_dir: ../../out/cache2
  frames_per_epoch: 150
runtime:                          # the MotionBEVConfig the model runs under
  preset: hdl64
  motion: {mode: causal}
arch:
  preset: motionbev-rt                 # grid 160x128x16, width 6
optim: {lr: 0.02, momentum: 0.9, weight_decay: 1.0e-4, warmup_iterations: 30, gamma: 0.92}
augment: {rotate: true, flip_x: true, flip_y: true, translate_std_m: [0.2, 0.2, 0.1],
          intensity_gain: [0.1, 2.0], intensity_zero: 0.1, blank_motion: 0.05}
loss: {ce_weight: 1.0, lovasz_weight: 1.0, class_weights: inverse_sqrt}
epochs: 30
batch_size: 2
num_threads: 1
seed: 0
output_dir: ../../out/train2/rt-causal
export_name: motionbev-rt-causal.pt
