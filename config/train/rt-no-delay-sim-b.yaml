# Stage b of the bundled no_delay model (motionbev-rt-no-delay.pt): fine-tunes stage a
# (rt-no-delay-sim.yaml, its best.pt) on twice the scenes (train + train2 of sim-v2-data.yaml),
# with motion evidence blanked in whole scans and in azimuth sectors (the moving points there
# trained as static), so that the model labels "moving" only where the motion channels say so.
# Run from the repo root after stage a:  motionbev train config/train/rt-no-delay-sim-b.yaml
# (add --resume to continue). Relative paths are relative to this file.
data:
  root: ../../out/sim2
  train: [SEQS]
  val: [val/sequences/00, val/sequences/01]
  cache_dir: ../../out/cache2
  frames_per_epoch: 300
runtime:
  preset: hdl64
  motion: {mode: no_delay}
arch:
  preset: motionbev-rt
init_from: ../../out/train2/rt-no-delay/best.pt
optim: {lr: 0.006, momentum: 0.9, weight_decay: 1.0e-4, warmup_iterations: 30, gamma: 0.97}
augment: {rotate: true, flip_x: true, flip_y: true, translate_std_m: [0.2, 0.2, 0.1],
          intensity_gain: [0.1, 2.0], intensity_zero: 0.1, blank_motion: 0.1,
          blank_sector: 0.4, blank_sector_deg: [30.0, 180.0]}
loss: {ce_weight: 1.0, lovasz_weight: 1.0, class_weights: inverse_sqrt}
epochs: 200
batch_size: 2
num_threads: 1
seed: 1
stop_after_s: 6600
output_dir: ../../out/train2/rt-no-delay-b
export_name: motionbev-rt-no-delay.pt
