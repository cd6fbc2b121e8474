# The shape of the DAG: dvc.yaml's matrices iterate over these lists (${pipeline.*}).
tasks: [rotate, track, push, wrench, insert]
labelers: [estimator, direct, oracle]
policies:                       # trainings per task (evaluate.methods name which one each method uses)
  - {labeler: estimator, head: diffusion, variant: full}
  - {labeler: direct, head: diffusion, variant: full}
  - {labeler: oracle, head: diffusion, variant: full}
  - {labeler: estimator, head: gaussian, variant: full}
  - {labeler: estimator, head: diffusion, variant: no_masked_noise}
  - {labeler: estimator, head: diffusion, variant: no_mask_aug}
methods: [ours, direct, oracle, gaussian, no_masked_noise, no_mask_aug]
imaps: [full, coords, inv_focal, none]
