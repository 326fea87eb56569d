# Causal model, width 12, thickets (round 2, session 25): the shipped causal file (session 19, the
# export of rt-causal-w12-person.yaml, copied to out/train2/shipped-s25/ as init_from) trained on
# with that run's recipe (lr 0.0015 x0.97 an epoch, moving person and two-wheeler voxels weighted
# 3x, weights averaged every 10 steps from epoch 3) on the data of rt-delayed-w12-thicket.yaml
# (session 24: the glazed recipe's splits without train-jit and train2-jit, plus train7, 60 glazed
# sequences with thickets, twice over). The person run's own data cannot be run again: its
# train3-glass split is no longer on disk. The shipped causal file puts 80.5 false moving points a
# frame on simulated vegetation on test, the most of the three modes (delayed 20.2, no-delay 37.4).
# Rule, written before the run (gated, float32, heldout.py): replace the shipped file if
#   1. the mean of test, test-glass, test2-glass and val-glass + val2-glass (pooled) is >= its
#      74.07 - 0.5 and none is below its figure - 1.5 (75.23 / 74.64 / 81.31 / 65.09),
#   2. each of the four is above the shipped no-delay file's (73.42 / 73.50 / 77.14 / 62.57: the
#      causal mode ships only while it beats D0), and
#   3. on test-thicket the moving IoU is >= the shipped file's + 1.0 and the false moving points
#      a frame on vegetation are <= 0.75 x the shipped file's (run on it while this run trains).
#   mkdir -p out/train2/shipped-s25 && cp motionbev_core/weights/motionbev-rt-causal.pt out/train2/shipped-s25/
#   motionbev train config/train/rt-causal-w12-thicket.yaml   (add --resume to continue)
# Relative paths are relative to this file.
data:
  root: ../../out/sim2
  train: [train/sequences/00, train/sequences/01, train/sequences/02, train/sequences/03,
          train/sequences/04, train/sequences/05, train/sequences/06, train/sequences/07,
          train/sequences/08, train2/sequences/00, train2/sequences/01, train2/sequences/02,
          train2/sequences/03, train2/sequences/04, train2/sequences/05, train2/sequences/06,
          train2/sequences/07, train2/sequences/08, train2/sequences/09, train2/sequences/10,
          train2/sequences/11, train2/sequences/12, train2/sequences/13, train2/sequences/14,
          train2/sequences/15, train2/sequences/16, train2/sequences/17, train2/sequences/18,
          train2/sequences/19, train2/sequences/20, train2/sequences/21, train2/sequences/22,
          train2/sequences/23, train2/sequences/24, train2/sequences/25, train2/sequences/26,
          train2/sequences/27, train2/sequences/28, train2/sequences/29, train2/sequences/30,
          train2/sequences/31, train2/sequences/32, train2/sequences/33, train2/sequences/34,
          train2/sequences/35, train2/sequences/36, train2/sequences/37, train2/sequences/38,
          train2/sequences/39, train3/sequences/00, train3/sequences/01, train3/sequences/02, train3/sequences/03, train3/sequences/04, train3/sequences/05, train3/sequences/06, train3/sequences/07, train3/sequences/08, train3/sequences/09, train3/sequences/10, train3/sequences/11, train3/sequences/12, train3/sequences/13, train3/sequences/14, train3/sequences/15,
          train3/sequences/00, train3/sequences/01, train3/sequences/02, train3/sequences/03, train3/sequences/04, train3/sequences/05, train3/sequences/06, train3/sequences/07, train3/sequences/08, train3/sequences/09, train3/sequences/10, train3/sequences/11, train3/sequences/12, train3/sequences/13, train3/sequences/14, train3/sequences/15,
          train4/sequences/00, train4/sequences/01, train4/sequences/02, train4/sequences/03, train4/sequences/04, train4/sequences/05, train4/sequences/06, train4/sequences/07, train4/sequences/08, train4/sequences/09, train4/sequences/10, train4/sequences/11, train4/sequences/12, train4/sequences/13, train4/sequences/14, train4/sequences/15, train4/sequences/16, train4/sequences/17, train4/sequences/18, train4/sequences/19, train4/sequences/20, train4/sequences/21, train4/sequences/22, train4/sequences/23, train4/sequences/24, train4/sequences/25, train4/sequences/26, train4/sequences/27, train4/sequences/28, train4/sequences/29, train4/sequences/30, train4/sequences/31, train4/sequences/32, train4/sequences/33, train4/sequences/34, train4/sequences/35, train4/sequences/36, train4/sequences/37, train4/sequences/38, train4/sequences/39, train4/sequences/40, train4/sequences/41, train4/sequences/42, train4/sequences/43, train4/sequences/44, train4/sequences/45, train4/sequences/46, train4/sequences/47, train4/sequences/48, train4/sequences/49, train4/sequences/50, train4/sequences/51, train4/sequences/52, train4/sequences/53, train4/sequences/54, train4/sequences/55, train4/sequences/56, train4/sequences/57, train4/sequences/58, train4/sequences/59,
          train4-jit/sequences/00, train4-jit/sequences/01, train4-jit/sequences/02, train4-jit/sequences/03, train4-jit/sequences/04, train4-jit/sequences/05, train4-jit/sequences/06, train4-jit/sequences/07, train4-jit/sequences/08, train4-jit/sequences/09, train4-jit/sequences/10, train4-jit/sequences/11, train4-jit/sequences/12, train4-jit/sequences/13, train4-jit/sequences/14, train4-jit/sequences/15, train4-jit/sequences/16, train4-jit/sequences/17, train4-jit/sequences/18, train4-jit/sequences/19, train4-jit/sequences/20, train4-jit/sequences/21, train4-jit/sequences/22, train4-jit/sequences/23, train4-jit/sequences/24, train4-jit/sequences/25, train4-jit/sequences/26, train4-jit/sequences/27, train4-jit/sequences/28, train4-jit/sequences/29, train4-jit/sequences/30, train4-jit/sequences/31, train4-jit/sequences/32, train4-jit/sequences/33, train4-jit/sequences/34, train4-jit/sequences/35, train4-jit/sequences/36, train4-jit/sequences/37, train4-jit/sequences/38, train4-jit/sequences/39, train4-jit/sequences/40, train4-jit/sequences/41, train4-jit/sequences/42, train4-jit/sequences/43, train4-jit/sequences/44, train4-jit/sequences/45, train4-jit/sequences/46, train4-jit/sequences/47, train4-jit/sequences/48, train4-jit/sequences/49, train4-jit/sequences/50, train4-jit/sequences/51, train4-jit/sequences/52, train4-jit/sequences/53, train4-jit/sequences/54, train4-jit/sequences/55, train4-jit/sequences/56, train4-jit/sequences/57, train4-jit/sequences/58, train4-jit/sequences/59,
          train2-cal3/sequences/00, train2-cal3/sequences/01, train2-cal3/sequences/02, train2-cal3/sequences/03, train2-cal3/sequences/04, train2-cal3/sequences/05, train2-cal3/sequences/06, train2-cal3/sequences/07, train2-cal3/sequences/08, train2-cal3/sequences/09, train2-cal3/sequences/10, train2-cal3/sequences/11, train2-cal3/sequences/12, train2-cal3/sequences/13, train2-cal3/sequences/14, train2-cal3/sequences/15, train2-cal3/sequences/16, train2-cal3/sequences/17, train2-cal3/sequences/18, train2-cal3/sequences/19, train2-cal3/sequences/20, train2-cal3/sequences/21, train2-cal3/sequences/22, train2-cal3/sequences/23, train2-cal3/sequences/24, train2-cal3/sequences/25, train2-cal3/sequences/26, train2-cal3/sequences/27, train2-cal3/sequences/28, train2-cal3/sequences/29, train2-cal3/sequences/30, train2-cal3/sequences/31, train2-cal3/sequences/32, train2-cal3/sequences/33, train2-cal3/sequences/34, train2-cal3/sequences/35, train2-cal3/sequences/36, train2-cal3/sequences/37, train2-cal3/sequences/38, train2-cal3/sequences/39,
          train4-cal6/sequences/00, train4-cal6/sequences/01, train4-cal6/sequences/02, train4-cal6/sequences/03, train4-cal6/sequences/04, train4-cal6/sequences/05, train4-cal6/sequences/06, train4-cal6/sequences/07, train4-cal6/sequences/08, train4-cal6/sequences/09, train4-cal6/sequences/10, train4-cal6/sequences/11, train4-cal6/sequences/12, train4-cal6/sequences/13, train4-cal6/sequences/14, train4-cal6/sequences/15, train4-cal6/sequences/16, train4-cal6/sequences/17, train4-cal6/sequences/18, train4-cal6/sequences/19,
          train5/sequences/00, train5/sequences/01, train5/sequences/02, train5/sequences/03, train5/sequences/04, train5/sequences/05, train5/sequences/06, train5/sequences/07, train5/sequences/08, train5/sequences/09, train5/sequences/10, train5/sequences/11, train5/sequences/12, train5/sequences/13, train5/sequences/14, train5/sequences/15, train5/sequences/16, train5/sequences/17, train5/sequences/18, train5/sequences/19, train5/sequences/20, train5/sequences/21, train5/sequences/22, train5/sequences/23,
          train6/sequences/00, train6/sequences/01, train6/sequences/02, train6/sequences/03, train6/sequences/04, train6/sequences/05, train6/sequences/06, train6/sequences/07, train6/sequences/08, train6/sequences/09, train6/sequences/10, train6/sequences/11, train6/sequences/12, train6/sequences/13, train6/sequences/14, train6/sequences/15, train6/sequences/16, train6/sequences/17, train6/sequences/18, train6/sequences/19, train6/sequences/20, train6/sequences/21, train6/sequences/22, train6/sequences/23, train6/sequences/24, train6/sequences/25, train6/sequences/26, train6/sequences/27, train6/sequences/28, train6/sequences/29, train6/sequences/30, train6/sequences/31, train6/sequences/32, train6/sequences/33, train6/sequences/34, train6/sequences/35,
          train5/sequences/00, train5/sequences/01, train5/sequences/02, train5/sequences/03, train5/sequences/04, train5/sequences/05, train5/sequences/06, train5/sequences/07, train5/sequences/08, train5/sequences/09, train5/sequences/10, train5/sequences/11, train5/sequences/12, train5/sequences/13, train5/sequences/14, train5/sequences/15, train5/sequences/16, train5/sequences/17, train5/sequences/18, train5/sequences/19, train5/sequences/20, train5/sequences/21, train5/sequences/22, train5/sequences/23,
          train6/sequences/00, train6/sequences/01, train6/sequences/02, train6/sequences/03, train6/sequences/04, train6/sequences/05, train6/sequences/06, train6/sequences/07, train6/sequences/08, train6/sequences/09, train6/sequences/10, train6/sequences/11, train6/sequences/12, train6/sequences/13, train6/sequences/14, train6/sequences/15, train6/sequences/16, train6/sequences/17, train6/sequences/18, train6/sequences/19, train6/sequences/20, train6/sequences/21, train6/sequences/22, train6/sequences/23, train6/sequences/24, train6/sequences/25, train6/sequences/26, train6/sequences/27, train6/sequences/28, train6/sequences/29, train6/sequences/30, train6/sequences/31, train6/sequences/32, train6/sequences/33, train6/sequences/34, train6/sequences/35,
          train7/sequences/00, train7/sequences/01, train7/sequences/02, train7/sequences/03, train7/sequences/04, train7/sequences/05, train7/sequences/06, train7/sequences/07, train7/sequences/08, train7/sequences/09, train7/sequences/10, train7/sequences/11, train7/sequences/12, train7/sequences/13, train7/sequences/14, train7/sequences/15, train7/sequences/16, train7/sequences/17, train7/sequences/18, train7/sequences/19, train7/sequences/20, train7/sequences/21, train7/sequences/22, train7/sequences/23, train7/sequences/24, train7/sequences/25, train7/sequences/26, train7/sequences/27, train7/sequences/28, train7/sequences/29, train7/sequences/30, train7/sequences/31, train7/sequences/32, train7/sequences/33, train7/sequences/34, train7/sequences/35, train7/sequences/36, train7/sequences/37, train7/sequences/38, train7/sequences/39, train7/sequences/40, train7/sequences/41, train7/sequences/42, train7/sequences/43, train7/sequences/44, train7/sequences/45, train7/sequences/46, train7/sequences/47, train7/sequences/48, train7/sequences/49, train7/sequences/50, train7/sequences/51, train7/sequences/52, train7/sequences/53, train7/sequences/54, train7/sequences/55, train7/sequences/56, train7/sequences/57, train7/sequences/58, train7/sequences/59,
          train7/sequences/00, train7/sequences/01, train7/sequences/02, train7/sequences/03, train7/sequences/04, train7/sequences/05, train7/sequences/06, train7/sequences/07, train7/sequences/08, train7/sequences/09, train7/sequences/10, train7/sequences/11, train7/sequences/12, train7/sequences/13, train7/sequences/14, train7/sequences/15, train7/sequences/16, train7/sequences/17, train7/sequences/18, train7/sequences/19, train7/sequences/20, train7/sequences/21, train7/sequences/22, train7/sequences/23, train7/sequences/24, train7/sequences/25, train7/sequences/26, train7/sequences/27, train7/sequences/28, train7/sequences/29, train7/sequences/30, train7/sequences/31, train7/sequences/32, train7/sequences/33, train7/sequences/34, train7/sequences/35, train7/sequences/36, train7/sequences/37, train7/sequences/38, train7/sequences/39, train7/sequences/40, train7/sequences/41, train7/sequences/42, train7/sequences/43, train7/sequences/44, train7/sequences/45, train7/sequences/46, train7/sequences/47, train7/sequences/48, train7/sequences/49, train7/sequences/50, train7/sequences/51, train7/sequences/52, train7/sequences/53, train7/sequences/54, train7/sequences/55, train7/sequences/56, train7/sequences/57, train7/sequences/58, train7/sequences/59]
  val: [val/sequences/00, val/sequences/01, val2/sequences/00, val2/sequences/01,
        val2/sequences/02, val2/sequences/03]
  cache_dir: ../../out/cache2
  frames_per_epoch: 300
runtime:
  preset: hdl64
  motion: {mode: causal}
  grid: {intensity_feature: false}
arch:
  preset: motionbev-rt
  overrides: {name: motionbev-rt12, width: 12}
optim: {lr: 0.0015, momentum: 0.9, weight_decay: 1.0e-4, warmup_iterations: 30, gamma: 0.97}
bn_recalibration_batches: 100
weight_averaging_from_epoch: 3
weight_averaging_every: 10
init_from: ../../out/train2/shipped-s25/motionbev-rt-causal.pt
augment: {rotate: true, flip_x: true, flip_y: true, translate_std_m: [0.2, 0.2, 0.1],
          blank_motion: 0.1, blank_sector: 0.4, blank_sector_deg: [30.0, 180.0]}
loss: {ce_weight: 1.0, lovasz_weight: 1.0, class_weights: inverse_sqrt,
       group_weights: {person: 3.0, two-wheeler: 3.0}}
epochs: 100
stop_after_s: 4500
batch_size: 2
num_threads: 1
seed: 26
output_dir: ../../out/train2/rt-causal-w12-thicket
export_name: motionbev-rt12-causal.pt
