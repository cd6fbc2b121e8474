# @package _global_
# Preset "small": the tiny preset with enough demos and training for the policies to succeed on a CPU, so that
# the success rates of ours / direct / oracle differ by more than their noise. The settings of the README's
# 200-demo comparison (sessions 10-11): 200 demos per task, 5000 steps, the rigid output with yaw-only rotation
# except on track, mirroring, turn oversampling, 20 held-out episodes. ~3-4 h on a 2-core CPU (15 policy
# trainings of ~7-10 min each); `dvc exp run -S experiment=small`.
defaults:
  - tiny
  - _self_
run:
  preset: small
pipeline:
  labelers: [estimator, direct, oracle]
  policies:
    - {labeler: estimator, head: gaussian, variant: full}
    - {labeler: direct, head: gaussian, variant: full}
    - {labeler: oracle, head: gaussian, variant: full}
  methods: [ours, direct, oracle]
demos:
  num_demos: {rotate: 200, track: 200, push: 200, wrench: 200, insert: 200}
policy:
  optim:
    steps: 5000
  augment:
    mirror_prob: 0.5              # never on wrench (augment.mirror_skip_tasks: a right-hand thread)
  rigid:
    vertical_unit_deg: 5.0
    tilt: false                   # 4-DoF: translation + yaw; the labels' tilt noise stops the turn (README)
  task_overrides:
    # the pen pitches 40-60 deg; at the 0.5-deg unit its 15 deg per prediction (31 units) drowns the carry to
    # the cable in the twist loss (1.6 units): session 19, oracle labels, 5-deg unit 3/20 and the tip on the cable
    # in 19/20 episodes, against 0/20 and 2/20
    track: [rigid.tilt=true, rigid.rotation_unit_deg=5.0]
  train:
    turn_oversample: 4
  loss:
    alpha: 0.0                    # the twist loss only
evaluate:
  episodes: 20
  methods:
    oracle: {label: "Oracle labels", source: checkpoint, labeler: oracle, head: gaussian, variant: full}
