# @package _global_
# Preset "ablations": the tiny preset plus the oracle upper bound and the paper's ablations at the same scale:
# the policy ablations of Table 2 (Gaussian head, diffusion without masked noise, without mask augmentation) and
# the intrinsics-map ablation of Figure 6 middle (one estimator per variant, eval_estimator.ablation).
# `dvc exp run -S experiment=ablations`; roughly three times the tiny preset's time.
defaults:
  - tiny
  - _self_
run:
  preset: ablations
pipeline:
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
evaluate:                 # the paper's heads: ours / direct with diffusion (tiny compares them with the Gaussian head)
  methods:
    ours: {label: "Ours (estimator labels + diffusion)", head: diffusion}
    direct: {label: "General Flow (direct labels + diffusion)", head: diffusion}
policy:
  head: diffusion         # the paper's head for a standalone train_policy (the DAG's matrix sets it)
  output: field           # the paper's whole-field head (the rigid output hurts the diffusion head at this budget)
