# @package _global_
# Preset "paper": the paper's settings (appendix A), sized for GPUs.
run:
  preset: paper
pipeline:                 # the paper's comparison and all of its ablations (Fig. 6 middle/right, Table 2)
  labelers: [estimator, direct, oracle]
  policies:
    - {labeler: estimator, head: diffusion, variant: full}
    - {labeler: direct, head: diffusion, variant: full}
    - {labeler: oracle, head: diffusion, variant: full}
    - {labeler: estimator, head: gaussian, variant: full}
    - {labeler: estimator, head: diffusion, variant: no_masked_noise}
    - {labeler: estimator, head: diffusion, variant: no_mask_aug}
  methods: [ours, direct, oracle, gaussian, no_masked_noise, no_mask_aug]
  imaps: [full, coords, inv_focal, none]
simgen:                   # paper sec. 3.2: 8M samples at 256x256 (~3 TB compressed; shard it over machines)
  height: 256
  width: 256
  num_train: 8000000
  num_val: 20000
  num_test: 20000
  samples_per_shard: 128
  workers: 0
sim:                      # D435 at 640x480, 30 Hz (paper sec. 5); demos 3-5 s at the demonstrator's own speed
  fps: 30.0
  msaa_samples: 4
  layout_yaw_deg: [-180.0, 180.0]   # any orientation (tiny: +-30 deg)
  round_slices: 28
  camera:
    width: 640
    height: 480
  hand:
    speed: 1.0
demos:                    # paper Table 4
  num_demos: {rotate: 80, track: 80, push: 80, wrench: 80, insert: 125}
  max_retries: 50
waving:                   # paper sec. 5.1: diverse objects and motions
  num_videos: 60
  duration_s: 5.0
estimator:                # appendix A: 48 base channels, AdamW lr 5e-5, weight decay 0.1, batch 48 per GPU
  f_ref: 800.0            # ~ median crop focal length at 256x256
  model:
    base_channels: 48
  norm:
    flow_scaling: pixels  # the paper's pixel-flow input (inverse focal lengths from the intrinsics map)
    flow_px_unit: 1.0     # 4x the pixels of the 64x64 tiny preset
    motion_base: none     # the paper's network predicts the whole field (tiny: a residual on a robust rigid fit)
  optim:
    lr: 5.0e-05
    weight_decay: 0.1
    warmup_steps: 1000
    ema_decay: 0.9999
  train:
    epochs: 10
    batch_size: 48
    val_batch_size: 96
    num_workers: 8
    checkpoint_every_steps: 2000
    log_every_steps: 50
  augment:                # Table 3 as written: mask iterations on every sample, wrong depth in frame 0 only
    clean_prob: 0.0       # every sample noised (tiny: a quarter clean, so the residual leaves good input alone)
    depth_mask_iter:
      prob: 1.0
      p_persistent: 0.0
    flow_z_mask_iter:
      prob: 1.0
label:                    # paper sec. 4: SAM2 + CoTracker3 need local checkpoints (label.segmenter.sam2.checkpoint,
  workers: 0              # label.tracker.cotracker.checkpoint); the defaults keep sim masks + LK so it runs as-is
  tracker:
    lk: {win_size: 21, max_level: 3}   # the tiny 7-px window, scaled to 640x480
  labeler:
    estimator:
      batch_size: 64
eval_estimator:
  synthetic:
    batch_size: 128
  waving:
    tracker:
      lk: {win_size: 21, max_level: 3}
  robustness:
    std_mm: [0.0, 1.0, 2.0, 5.0, 10.0, 20.0, 40.0]
  ablation:
    epochs: 1             # each ablation model sees 8M samples once
evaluate:                 # paper Figure 6 right / Table 2 report rates over tens of trials per task
  episodes: 20
  max_steps_factor: 2.0
  methods:                # the paper's heads (tiny: Gaussian)
    ours: {label: "Ours (estimator labels + diffusion)", head: diffusion}
    direct: {label: "General Flow (direct labels + diffusion)", head: diffusion}
  control:
    gain: 1.0             # the human's speed
  video:
    episodes: 3
policy:                   # appendix A: 48 base channels, 4 down / 4 up, AdamW lr 1e-4, wd 0.01, batch 48, 1000 epochs
  head: diffusion         # the paper's head for a standalone train_policy (the DAG's matrix sets it)
  height: 192             # the segmented full frame (640x480 / 2.5), as the paper
  width: 256
  view: full
  horizon: 10            # 1/3 s ahead at 30 fps (tiny: 5 frames at 15 fps)
  output: field          # the paper's whole-field head (tiny: rigid twist votes)
  model:
    base_channels: 48
    channel_mults: [1, 2, 4, 8, 16]
  optim:
    lr: 1.0e-04
    weight_decay: 0.01
    batch_size: 48
    steps: 0
    epochs: 1000.0
    warmup_steps: 1000
    ema_decay: 0.999
  train:
    val_max_frames: 512
    val_batch_size: 64
    val_every_steps: 5000
    checkpoint_every_steps: 2000
    log_every_steps: 50
