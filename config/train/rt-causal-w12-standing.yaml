# Causal model, width 12, standing road users weighted (round 2, session 22): the shipped causal
# file (session 19, the export of rt-causal-w12-person.yaml, copied to out/train2/shipped-s19/ as
# init_from) trained on with the cross-entropy weight of static voxels of road users that stand
# (parked, waiting; loss.standing_weights) at 2, persons and two-wheelers moving at 3 as before,
# on the same data, at lr 0.0015 x0.97 an epoch, weights averaged every 10 steps from epoch 3.
# On the test split 82 % of the shipped file's false moving points are on standing road users
# (890 of 1,087 a frame; heldout's "false on road users").
# Rule, written before the run: replace the shipped file if the mean of test, test-glass,
# test2-glass and val-glass + val2-glass (pooled) is >= its 74.07 + 0.5, none is below its figure
# - 1.0, and person recall on test stays >= 53.0 % (shipped 58.0).
# Run in session 22 for 8 epochs (beside the delayed and no-delay runs): training
# validation (val + val2, ungated) 72.4-74.3 % in the epochs on record (1-4, 7, 8; 5 and 6 were
# not noted) against the init file's 74.32 % (session 19), below it in each; cut off by a restart of the machine, which also lost out/ (the run
# and its export), so the rule was never applied. Not shipped; not run again.
#   mkdir -p out/train2/shipped-s19 && cp motionbev_core/weights/motionbev-rt-causal.pt out/train2/shipped-s19/
#   motionbev train config/train/rt-causal-w12-standing.yaml   (add --resume to continue)
# Relative paths are relative to this file.
data:
  root: ../../out/sim2
  train: [train/sequences/00, train/sequences/01, train/sequences/02, train/sequences/03,
          train/sequences/04, train/sequences/05, train/sequences/06, train/sequences/07,
          train/sequences/08, train-jit/sequences/00, train-jit/sequences/01,
          train-jit/sequences/02, train-jit/sequences/03, train-jit/sequences/04,
          train-jit/sequences/05, train-jit/sequences/06, train-jit/sequences/07,
          train-jit/sequences/08, train2/sequences/00, train2/sequences/01, train2/sequences/02,
          train2/sequences/03, train2/sequences/04, train2/sequences/05, train2/sequences/06,
          train2/sequences/07, train2/sequences/08, train2/sequences/09, train2/sequences/10,
          train2/sequences/11, train2/sequences/12, train2/sequences/13, train2/sequences/14,
          train2/sequences/15, train2/sequences/16, train2/sequences/17, train2/sequences/18,
          train2/sequences/19, train2/sequences/20, train2/sequences/21, train2/sequences/22,
          train2/sequences/23, train2/sequences/24, train2/sequences/25, train2/sequences/26,
          train2/sequences/27, train2/sequences/28, train2/sequences/29, train2/sequences/30,
          train2/sequences/31, train2/sequences/32, train2/sequences/33, train2/sequences/34,
          train2/sequences/35, train2/sequences/36, train2/sequences/37, train2/sequences/38,
          train2/sequences/39, train2-jit/sequences/00, train2-jit/sequences/01,
          train2-jit/sequences/02, train2-jit/sequences/03, train2-jit/sequences/04,
          train2-jit/sequences/05, train2-jit/sequences/06, train2-jit/sequences/07,
          train2-jit/sequences/08, train2-jit/sequences/09, train2-jit/sequences/10,
          train2-jit/sequences/11, train2-jit/sequences/12, train2-jit/sequences/13,
          train2-jit/sequences/14, train2-jit/sequences/15, train2-jit/sequences/16,
          train2-jit/sequences/17, train2-jit/sequences/18, train2-jit/sequences/19,
          train2-jit/sequences/20, train2-jit/sequences/21, train2-jit/sequences/22,
          train2-jit/sequences/23, train2-jit/sequences/24, train2-jit/sequences/25,
          train2-jit/sequences/26, train2-jit/sequences/27, train2-jit/sequences/28,
          train2-jit/sequences/29, train2-jit/sequences/30, train2-jit/sequences/31,
          train2-jit/sequences/32, train2-jit/sequences/33, train2-jit/sequences/34,
          train2-jit/sequences/35, train2-jit/sequences/36, train2-jit/sequences/37,
          train2-jit/sequences/38, train2-jit/sequences/39, train3/sequences/00,
          train3/sequences/01, train3/sequences/02, train3/sequences/03, train3/sequences/04,
          train3/sequences/05, train3/sequences/06, train3/sequences/07, train3/sequences/08,
          train3/sequences/09, train3/sequences/10, train3/sequences/11, train3/sequences/12,
          train3/sequences/13, train3/sequences/14, train3/sequences/15, train3/sequences/00,
          train3/sequences/01, train3/sequences/02, train3/sequences/03, train3/sequences/04,
          train3/sequences/05, train3/sequences/06, train3/sequences/07, train3/sequences/08,
          train3/sequences/09, train3/sequences/10, train3/sequences/11, train3/sequences/12,
          train3/sequences/13, train3/sequences/14, train3/sequences/15, train2-cal3/sequences/00,
          train2-cal3/sequences/01, train2-cal3/sequences/02, train2-cal3/sequences/03,
          train2-cal3/sequences/04, train2-cal3/sequences/05, train2-cal3/sequences/06,
          train2-cal3/sequences/07, train2-cal3/sequences/08, train2-cal3/sequences/09,
          train2-cal3/sequences/10, train2-cal3/sequences/11, train2-cal3/sequences/12,
          train2-cal3/sequences/13, train2-cal3/sequences/14, train2-cal3/sequences/15,
          train2-cal3/sequences/16, train2-cal3/sequences/17, train2-cal3/sequences/18,
          train2-cal3/sequences/19, train2-cal3/sequences/20, train2-cal3/sequences/21,
          train2-cal3/sequences/22, train2-cal3/sequences/23, train2-cal3/sequences/24,
          train2-cal3/sequences/25, train2-cal3/sequences/26, train2-cal3/sequences/27,
          train2-cal3/sequences/28, train2-cal3/sequences/29, train2-cal3/sequences/30,
          train2-cal3/sequences/31, train2-cal3/sequences/32, train2-cal3/sequences/33,
          train2-cal3/sequences/34, train2-cal3/sequences/35, train2-cal3/sequences/36,
          train2-cal3/sequences/37, train2-cal3/sequences/38, train2-cal3/sequences/39,
          train4-cal6/sequences/00, train4-cal6/sequences/01, train4-cal6/sequences/02,
          train4-cal6/sequences/03, train4-cal6/sequences/04, train4-cal6/sequences/05,
          train4-cal6/sequences/06, train4-cal6/sequences/07, train4-cal6/sequences/08,
          train4-cal6/sequences/09, train4-cal6/sequences/10, train4-cal6/sequences/11,
          train4-cal6/sequences/12, train4-cal6/sequences/13, train4-cal6/sequences/14,
          train4-cal6/sequences/15, train4-cal6/sequences/16, train4-cal6/sequences/17,
          train4-cal6/sequences/18, train4-cal6/sequences/19, train5/sequences/00,
          train5/sequences/01, train5/sequences/02, train5/sequences/03, train5/sequences/04,
          train5/sequences/05, train5/sequences/06, train5/sequences/07, train5/sequences/08,
          train5/sequences/09, train5/sequences/10, train5/sequences/11, train5/sequences/12,
          train5/sequences/13, train5/sequences/14, train5/sequences/15, train5/sequences/16,
          train5/sequences/17, train5/sequences/18, train5/sequences/19, train5/sequences/20,
          train5/sequences/21, train5/sequences/22, train5/sequences/23, train6/sequences/00,
          train6/sequences/01, train6/sequences/02, train6/sequences/03, train6/sequences/04,
          train6/sequences/05, train6/sequences/06, train6/sequences/07, train6/sequences/08,
          train6/sequences/09, train6/sequences/10, train6/sequences/11, train6/sequences/12,
          train6/sequences/13, train6/sequences/14, train6/sequences/15, train6/sequences/16,
          train6/sequences/17, train6/sequences/18, train6/sequences/19, train6/sequences/20,
          train6/sequences/21, train6/sequences/22, train6/sequences/23, train6/sequences/24,
          train6/sequences/25, train6/sequences/26, train6/sequences/27, train6/sequences/28,
          train6/sequences/29, train6/sequences/30, train6/sequences/31, train6/sequences/32,
          train6/sequences/33, train6/sequences/34, train6/sequences/35, train3-glass/sequences/00,
          train3-glass/sequences/01, train3-glass/sequences/02, train3-glass/sequences/03,
          train3-glass/sequences/04, train3-glass/sequences/05, train3-glass/sequences/06,
          train3-glass/sequences/07, train3-glass/sequences/08, train3-glass/sequences/09,
          train3-glass/sequences/10, train3-glass/sequences/11, train3-glass/sequences/12,
          train3-glass/sequences/13, train3-glass/sequences/14, train3-glass/sequences/15]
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
init_from: ../../out/train2/shipped-s19/motionbev-rt-causal.pt
augment: {rotate: true, flip_x: true, flip_y: true, translate_std_m: [0.2, 0.2, 0.1],
          blank_motion: 0.1, blank_sector: 0.4, blank_sector_deg: [30.0, 180.0]}
loss: {ce_weight: 1.0, lovasz_weight: 1.0, class_weights: inverse_sqrt,
       group_weights: {person: 3.0, two-wheeler: 3.0},
       standing_weights: {car: 2.0, large: 2.0, two-wheeler: 2.0, person: 2.0}}
epochs: 100
stop_after_s: 3000
batch_size: 2
num_threads: 1
seed: 29
output_dir: ../../out/train2/rt-causal-w12-standing
export_name: motionbev-rt12-causal.pt
