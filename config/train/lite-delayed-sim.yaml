# motionbev-lite, delayed mode, trained on simulated HDL-64 streets (the bundled default for
# mode=delayed). Make the data first, from the repo root (simulator version 1):
#   motionbev simulate out/sim/train --sequences 6 --frames 150 --seed 100
#   motionbev simulate out/sim/val --sequences 1 --frames 120 --seed 200
#   motionbev simulate out/sim/test --sequences 2 --frames 120 --seed 300   # held out
# then: motionbev train config/train/lite-delayed-sim.yaml   (add --resume to continue)
# Relative paths are relative to this file.
data:
  root: ../../out/sim
  train: [train/sequences/00, train/sequences/01, train/sequences/02, train/sequences/03,
          train/sequences/04, train/sequences/05]
  val: [val/sequences/00]
  cache_dir: ../../out/cache
runtime:                          # the MotionBEVConfig the model runs under
  preset: hdl64
  motion: {mode: delayed}
arch:
  preset: motionbev-lite               # grid 240x180x16, width 8
optim: {lr: 0.02, momentum: 0.9, weight_decay: 1.0e-4, warmup_iterations: 200, gamma: 0.8}
augment: {rotate: true, flip_x: true, flip_y: true, translate_std_m: [0.2, 0.2, 0.0]}
loss: {ce_weight: 1.0, lovasz_weight: 1.0, class_weights: inverse_sqrt}
epochs: 4
batch_size: 2
num_threads: 1
seed: 0
output_dir: ../../out/train/lite-delayed
export_name: motionbev-lite-delayed.pt
