# @package _global_
# Preset "smoke": seconds-scale, used by the tests (end-to-end DAG in a test).
run:
  preset: smoke
  num_threads: 1          # the tests run stages in parallel (pytest -n 2)
pipeline:                 # the smallest DAG in which every stage runs once
  tasks: [push]
  labelers: [estimator, direct]
  policies:
    - {labeler: estimator, head: diffusion, variant: full}
    - {labeler: estimator, head: gaussian, variant: full}
  methods: [ours, gaussian]
  imaps: [none]
simgen:
  height: 32
  width: 32
  num_train: 64
  num_val: 16
  num_test: 16
  samples_per_shard: 32
estimator:                # seconds: a 4-level U-Net of 8 base channels, 2 short epochs
  model:
    base_channels: 8
    channel_mults: [1, 2, 4, 8]
  optim:
    warmup_steps: 2
  train:
    epochs: 2
    batch_size: 8
    val_batch_size: 16
    checkpoint_every_steps: 4
    log_every_steps: 2
    figures: 0
label:                    # seconds: a few frames per video, one short overlay
  max_frames: 4
  overlay:
    max_frames: 4
eval_estimator:           # seconds: a handful of samples / pairs, two noise levels, ablation models of 1 epoch
  synthetic:
    max_samples: 16
  waving:
    max_videos: 2
    max_frames: 4
  robustness:
    std_mm: [0.0, 10.0]
  ablation:
    epochs: 1
  figures:
    max_frames: 4
policy:                   # seconds: a 3-level U-Net of 8 base channels at 24x32, 30 steps
  height: 24
  width: 32
  horizon: 2
  model:
    base_channels: 8
    channel_mults: [1, 2, 4]
  optim:
    batch_size: 8
    steps: 30
    warmup_steps: 3
  train:
    val_max_frames: 16
    val_batch_size: 16
    checkpoint_every_steps: 10
    log_every_steps: 5
    figures: 2
evaluate:                 # seconds: one short episode per task x method
  episodes: 1
  max_steps_factor: 0.1
  min_steps: 4
  methods:                # both heads in the loop: ours with diffusion (as the paper), gaussian
    ours: {head: diffusion}
  video:
    episodes: 1
    upscale: 1
sim:                      # seconds: 64x48 at 10 fps, demonstrator twice as fast (~2 s demos)
  fps: 10.0
  camera:
    width: 64
    height: 48
  hand:
    speed: 2.0
demos:
  num_demos: {rotate: 1, track: 1, push: 1, wrench: 1, insert: 1}
  log_videos: 1
waving:
  num_videos: 2
  duration_s: 1.0
