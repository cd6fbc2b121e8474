# The shape of the DAG: dvc.yaml's matrices iterate over these lists (${pipeline.*}).
# Default = the tiny preset: the paper's main comparison (Figure 6 right) on all five tasks; the ablations
# (policy heads / masking, intrinsics map) are in conf/experiment/ablations.yaml and the paper preset.
tasks: [rotate, track, push, wrench, insert]
labelers: [estimator, direct, oracle]
policies:                       # trainings per task (evaluate.methods name which one each method uses)
  - {labeler: estimator, head: diffusion, variant: full}
  - {labeler: direct, head: diffusion, variant: full}
  - {labeler: oracle, head: diffusion, variant: full}
methods: [ours, direct, oracle]
imaps: []                       # intrinsics-map ablation variants (train_estimator_ablation); none here
