# The reference MotionBEV architecture (480x360x32, width 32, delayed mode) on the real
# SemanticKITTI dataset, with the usual MOS split (train 00-07 and 09-10, validate on 08).
# Set data.root to your dataset's sequences folder. Meant for GPUs:
#   torchrun --nproc_per_node 4 "$(which motionbev)" train config/train/reference-delayed-semantickitti.yaml
# (or `motionbev train ...` for one process). The cache takes about 2.8 MB per scan
# (measured on simulated 124k-point HDL-64 scans): some 65 GB for the 23,201 scans of 00-10.
data:
  root: /data/semantickitti/dataset/sequences
  train: ["00", "01", "02", "03", "04", "05", "06", "07", "09", "10"]
  val: ["08"]
  cache_dir: /data/semantickitti/motionbev-cache
  num_workers: 4
runtime:
  preset: hdl64
  motion: {mode: delayed}
arch:
  preset: motionbev
optim: {lr: 0.02, momentum: 0.9, weight_decay: 1.0e-4, warmup_iterations: 1000, gamma: 0.95}
augment: {rotate: true, flip_x: true, flip_y: true, translate_std_m: [0.2, 0.2, 0.0]}
epochs: 50
batch_size: 4
num_threads: 8
device: auto
sync_batchnorm: true
seed: 0
output_dir: /data/semantickitti/motionbev-runs/reference-delayed
export_name: motionbev-semantickitti-delayed.pt
