# Delayed model, width 12, odometry scale errors (round 2, session 26): the shipped delayed file
# (session 14, copied to out/train2/shipped-s24/ as init_from) trained on with the recipe of
# rt-delayed-w12-thicket.yaml (session 24) at half its learning rate (lr 0.0015 x0.97 an epoch,
# weights averaged every 10 steps from epoch 3), its data changed in two places: train4-jit (4 %
# scale spread) gives way to train4-scl, and the second copy of train7 to train7-scl. Both are
# pose-error copies (training/posejitter.py --scale-std 0.08, seeds 42 and 41: each sequence's
# odometry steps scaled by 1 + N(0, 0.08), plus the default per-frame noise), made because the
# shipped file loses 3.3 and 4.6 points on the test scenes when every odometry step is 10 % short
# or long (test-scalem10 / test-scalep10: 73.7 / 72.4 against 76.95; the cruise hdl64 sequence
# 84.5 -> 69.3), and its false moving points a frame rise from 664 to 1,063. Real odometry errs
# that much: the issue measured KISS-ICP's steps on real KITTI 00's first frames at 0.7-0.8 m
# where the GT poses say 0.86. Selection: val + val2 and their scale copies val-scl, val2-scl
# (seeds 43, 44).
# Rule, written before the run (gated, float32, heldout.py): replace the shipped file if
#   1. the mean of test, test-glass, test2-glass and val-glass + val2-glass (pooled) is >= its
#      75.30 - 0.5 and none is below its figure - 1.5 (76.95 / 72.55 / 83.76 / 67.95),
#   2. the mean of test-scalem10 and test-scalep10 is >= the shipped file's + 2.0 (73.05 + 2.0),
#      and
#   3. its false moving points a frame on test-scalem10 are <= the shipped file's (1,063.2).
# If the export fails the rule, the plain mean of its weights and the shipped file's (motionbev
# average-models, 0.5 / 0.5) is judged by the same rule; nothing else is tried.
#   python -m motionbev_core.training.posejitter out/sim2/test out/sim2/test-scalem10 --no-odometry --scale-bias=-0.1 --seed 31
#   python -m motionbev_core.training.posejitter out/sim2/test out/sim2/test-scalep10 --no-odometry --scale-bias=0.1 --seed 31
#   python -m motionbev_core.training.posejitter out/sim2/train7 out/sim2/train7-scl --scale-std 0.08 --seed 41
#   python -m motionbev_core.training.posejitter out/sim2/train4 out/sim2/train4-scl --scale-std 0.08 --seed 42
#   python -m motionbev_core.training.posejitter out/sim2/val out/sim2/val-scl --scale-std 0.08 --seed 43
#   python -m motionbev_core.training.posejitter out/sim2/val2 out/sim2/val2-scl --scale-std 0.08 --seed 44
#   motionbev train config/train/rt-delayed-w12-scale.yaml   (add --resume to continue)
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
          train4-scl/sequences/00, train4-scl/sequences/01, train4-scl/sequences/02, train4-scl/sequences/03, train4-scl/sequences/04, train4-scl/sequences/05, train4-scl/sequences/06, train4-scl/sequences/07, train4-scl/sequences/08, train4-scl/sequences/09, train4-scl/sequences/10, train4-scl/sequences/11, train4-scl/sequences/12, train4-scl/sequences/13, train4-scl/sequences/14, train4-scl/sequences/15, train4-scl/sequences/16, train4-scl/sequences/17, train4-scl/sequences/18, train4-scl/sequences/19, train4-scl/sequences/20, train4-scl/sequences/21, train4-scl/sequences/22, train4-scl/sequences/23, train4-scl/sequences/24, train4-scl/sequences/25, train4-scl/sequences/26, train4-scl/sequences/27, train4-scl/sequences/28, train4-scl/sequences/29, train4-scl/sequences/30, train4-scl/sequences/31, train4-scl/sequences/32, train4-scl/sequences/33, train4-scl/sequences/34, train4-scl/sequences/35, train4-scl/sequences/36, train4-scl/sequences/37, train4-scl/sequences/38, train4-scl/sequences/39, train4-scl/sequences/40, train4-scl/sequences/41, train4-scl/sequences/42, train4-scl/sequences/43, train4-scl/sequences/44, train4-scl/sequences/45, train4-scl/sequences/46, train4-scl/sequences/47, train4-scl/sequences/48, train4-scl/sequences/49, train4-scl/sequences/50, train4-scl/sequences/51, train4-scl/sequences/52, train4-scl/sequences/53, train4-scl/sequences/54, train4-scl/sequences/55, train4-scl/sequences/56, train4-scl/sequences/57, train4-scl/sequences/58, train4-scl/sequences/59,
          train2-cal3/sequences/00, train2-cal3/sequences/01, train2-cal3/sequences/02, train2-cal3/sequences/03, train2-cal3/sequences/04, train2-cal3/sequences/05, train2-cal3/sequences/06, train2-cal3/sequences/07, train2-cal3/sequences/08, train2-cal3/sequences/09, train2-cal3/sequences/10, train2-cal3/sequences/11, train2-cal3/sequences/12, train2-cal3/sequences/13, train2-cal3/sequences/14, train2-cal3/sequences/15, train2-cal3/sequences/16, train2-cal3/sequences/17, train2-cal3/sequences/18, train2-cal3/sequences/19, train2-cal3/sequences/20, train2-cal3/sequences/21, train2-cal3/sequences/22, train2-cal3/sequences/23, train2-cal3/sequences/24, train2-cal3/sequences/25, train2-cal3/sequences/26, train2-cal3/sequences/27, train2-cal3/sequences/28, train2-cal3/sequences/29, train2-cal3/sequences/30, train2-cal3/sequences/31, train2-cal3/sequences/32, train2-cal3/sequences/33, train2-cal3/sequences/34, train2-cal3/sequences/35, train2-cal3/sequences/36, train2-cal3/sequences/37, train2-cal3/sequences/38, train2-cal3/sequences/39,
          train4-cal6/sequences/00, train4-cal6/sequences/01, train4-cal6/sequences/02, train4-cal6/sequences/03, train4-cal6/sequences/04, train4-cal6/sequences/05, train4-cal6/sequences/06, train4-cal6/sequences/07, train4-cal6/sequences/08, train4-cal6/sequences/09, train4-cal6/sequences/10, train4-cal6/sequences/11, train4-cal6/sequences/12, train4-cal6/sequences/13, train4-cal6/sequences/14, train4-cal6/sequences/15, train4-cal6/sequences/16, train4-cal6/sequences/17, train4-cal6/sequences/18, train4-cal6/sequences/19,
          train5/sequences/00, train5/sequences/01, train5/sequences/02, train5/sequences/03, train5/sequences/04, train5/sequences/05, train5/sequences/06, train5/sequences/07, train5/sequences/08, train5/sequences/09, train5/sequences/10, train5/sequences/11, train5/sequences/12, train5/sequences/13, train5/sequences/14, train5/sequences/15, train5/sequences/16, train5/sequences/17, train5/sequences/18, train5/sequences/19, train5/sequences/20, train5/sequences/21, train5/sequences/22, train5/sequences/23,
          train6/sequences/00, train6/sequences/01, train6/sequences/02, train6/sequences/03, train6/sequences/04, train6/sequences/05, train6/sequences/06, train6/sequences/07, train6/sequences/08, train6/sequences/09, train6/sequences/10, train6/sequences/11, train6/sequences/12, train6/sequences/13, train6/sequences/14, train6/sequences/15, train6/sequences/16, train6/sequences/17, train6/sequences/18, train6/sequences/19, train6/sequences/20, train6/sequences/21, train6/sequences/22, train6/sequences/23, train6/sequences/24, train6/sequences/25, train6/sequences/26, train6/sequences/27, train6/sequences/28, train6/sequences/29, train6/sequences/30, train6/sequences/31, train6/sequences/32, train6/sequences/33, train6/sequences/34, train6/sequences/35,
          train5/sequences/00, train5/sequences/01, train5/sequences/02, train5/sequences/03, train5/sequences/04, train5/sequences/05, train5/sequences/06, train5/sequences/07, train5/sequences/08, train5/sequences/09, train5/sequences/10, train5/sequences/11, train5/sequences/12, train5/sequences/13, train5/sequences/14, train5/sequences/15, train5/sequences/16, train5/sequences/17, train5/sequences/18, train5/sequences/19, train5/sequences/20, train5/sequences/21, train5/sequences/22, train5/sequences/23,
          train6/sequences/00, train6/sequences/01, train6/sequences/02, train6/sequences/03, train6/sequences/04, train6/sequences/05, train6/sequences/06, train6/sequences/07, train6/sequences/08, train6/sequences/09, train6/sequences/10, train6/sequences/11, train6/sequences/12, train6/sequences/13, train6/sequences/14, train6/sequences/15, train6/sequences/16, train6/sequences/17, train6/sequences/18, train6/sequences/19, train6/sequences/20, train6/sequences/21, train6/sequences/22, train6/sequences/23, train6/sequences/24, train6/sequences/25, train6/sequences/26, train6/sequences/27, train6/sequences/28, train6/sequences/29, train6/sequences/30, train6/sequences/31, train6/sequences/32, train6/sequences/33, train6/sequences/34, train6/sequences/35,
          train7/sequences/00, train7/sequences/01, train7/sequences/02, train7/sequences/03, train7/sequences/04, train7/sequences/05, train7/sequences/06, train7/sequences/07, train7/sequences/08, train7/sequences/09, train7/sequences/10, train7/sequences/11, train7/sequences/12, train7/sequences/13, train7/sequences/14, train7/sequences/15, train7/sequences/16, train7/sequences/17, train7/sequences/18, train7/sequences/19, train7/sequences/20, train7/sequences/21, train7/sequences/22, train7/sequences/23, train7/sequences/24, train7/sequences/25, train7/sequences/26, train7/sequences/27, train7/sequences/28, train7/sequences/29, train7/sequences/30, train7/sequences/31, train7/sequences/32, train7/sequences/33, train7/sequences/34, train7/sequences/35, train7/sequences/36, train7/sequences/37, train7/sequences/38, train7/sequences/39, train7/sequences/40, train7/sequences/41, train7/sequences/42, train7/sequences/43, train7/sequences/44, train7/sequences/45, train7/sequences/46, train7/sequences/47, train7/sequences/48, train7/sequences/49, train7/sequences/50, train7/sequences/51, train7/sequences/52, train7/sequences/53, train7/sequences/54, train7/sequences/55, train7/sequences/56, train7/sequences/57, train7/sequences/58, train7/sequences/59,
          train7-scl/sequences/00, train7-scl/sequences/01, train7-scl/sequences/02, train7-scl/sequences/03, train7-scl/sequences/04, train7-scl/sequences/05, train7-scl/sequences/06, train7-scl/sequences/07, train7-scl/sequences/08, train7-scl/sequences/09, train7-scl/sequences/10, train7-scl/sequences/11, train7-scl/sequences/12, train7-scl/sequences/13, train7-scl/sequences/14, train7-scl/sequences/15, train7-scl/sequences/16, train7-scl/sequences/17, train7-scl/sequences/18, train7-scl/sequences/19, train7-scl/sequences/20, train7-scl/sequences/21, train7-scl/sequences/22, train7-scl/sequences/23, train7-scl/sequences/24, train7-scl/sequences/25, train7-scl/sequences/26, train7-scl/sequences/27, train7-scl/sequences/28, train7-scl/sequences/29, train7-scl/sequences/30, train7-scl/sequences/31, train7-scl/sequences/32, train7-scl/sequences/33, train7-scl/sequences/34, train7-scl/sequences/35, train7-scl/sequences/36, train7-scl/sequences/37, train7-scl/sequences/38, train7-scl/sequences/39, train7-scl/sequences/40, train7-scl/sequences/41, train7-scl/sequences/42, train7-scl/sequences/43, train7-scl/sequences/44, train7-scl/sequences/45, train7-scl/sequences/46, train7-scl/sequences/47, train7-scl/sequences/48, train7-scl/sequences/49, train7-scl/sequences/50, train7-scl/sequences/51, train7-scl/sequences/52, train7-scl/sequences/53, train7-scl/sequences/54, train7-scl/sequences/55, train7-scl/sequences/56, train7-scl/sequences/57, train7-scl/sequences/58, train7-scl/sequences/59]
  val: [val/sequences/00, val/sequences/01, val2/sequences/00, val2/sequences/01,
        val2/sequences/02, val2/sequences/03, val-scl/sequences/00, val-scl/sequences/01,
        val2-scl/sequences/00, val2-scl/sequences/01, val2-scl/sequences/02,
        val2-scl/sequences/03]
  cache_dir: ../../out/cache2
  frames_per_epoch: 300
runtime:
  preset: hdl64
  motion: {mode: delayed}
  grid: {intensity_feature: false}
arch:
  preset: motionbev-rt
  overrides: {name: motionbev-rt12, width: 12}
optim: {lr: 0.0015, momentum: 0.9, weight_decay: 1.0e-4, warmup_iterations: 30, gamma: 0.97}
bn_recalibration_batches: 100
weight_averaging_from_epoch: 3
weight_averaging_every: 10
init_from: ../../out/train2/shipped-s24/motionbev-rt-delayed.pt
augment: {rotate: true, flip_x: true, flip_y: true, translate_std_m: [0.2, 0.2, 0.1],
          blank_motion: 0.1, blank_sector: 0.4, blank_sector_deg: [30.0, 180.0]}
loss: {ce_weight: 1.0, lovasz_weight: 1.0, class_weights: inverse_sqrt}
epochs: 100
stop_after_s: 4800
batch_size: 2
num_threads: 2
seed: 26
output_dir: ../../out/train2/rt-delayed-w12-scale
export_name: motionbev-rt12-delayed.pt
