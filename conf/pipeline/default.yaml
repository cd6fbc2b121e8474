# The shape of the DAG: dvc.yaml's matrices iterate over these lists (${pipeline.*}).
# Default = the tiny preset: the paper's main comparison (Figure 6 right: ours vs General Flow) on all five
# tasks; the oracle upper bound and the ablations (policy heads / masking, intrinsics map) are in
# conf/experiment/ablations.yaml and the paper preset.
tasks: [rotate, track, push, wrench, insert]
labelers: [estimator, direct]
policies:                       # trainings per task (evaluate.methods name which one each method uses)
  - {labeler: estimator, head: gaussian, variant: full}     # tiny: Gaussian head (evaluate.methods.ours/direct)
  - {labeler: direct, head: gaussian, variant: full}
methods: [ours, direct]
imaps: []                       # intrinsics-map ablation variants (train_estimator_ablation); none here
