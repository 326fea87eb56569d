# Stage c of the bundled no_delay model (motionbev-rt-no-delay.pt): stage b (rt-no-delay-sim-b.yaml, its
# best.pt) trained on without the intensity feature (grid.intensity_feature: false, carried by
# the model file): intensity scales differ by sensor and driver (Ouster reflectivity 0-255,
# KITTI 0-1, ...) and the simulator's intensity matches none of them (the realism table in the
# model card), so a model that uses it learns a cue that does not carry over.
# Run from the repo root after stage b:  motionbev train config/train/rt-no-delay-sim-c.yaml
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
  grid: {intensity_feature: false}
arch:
  preset: motionbev-rt
init_from: ../../out/train2/rt-no-delay-b/best.pt
optim: {lr: 0.005, momentum: 0.9, weight_decay: 1.0e-4, warmup_iterations: 30, gamma: 0.97}
augment: {rotate: true, flip_x: true, flip_y: true, translate_std_m: [0.2, 0.2, 0.1],
          blank_motion: 0.1, blank_sector: 0.4, blank_sector_deg: [30.0, 180.0]}
loss: {ce_weight: 1.0, lovasz_weight: 1.0, class_weights: inverse_sqrt}
epochs: 200
batch_size: 2
num_threads: 1
seed: 2
stop_after_s: 2400
output_dir: ../../out/train2/rt-no-delay-c
export_name: motionbev-rt-no-delay.pt
