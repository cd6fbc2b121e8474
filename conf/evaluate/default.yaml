# Group `evaluate` (motionfield.evaluation.config.EvaluateConfig): closed-loop rollouts of one method's policy on
# one task -> <out_dir>/<task>/<method>.json. Every field, at the tiny preset's values. DVC runs it as a matrix
# over pipeline.tasks x pipeline.methods (dvc.yaml). A method picks <policy.out_dir>/<task>/<labeler>/<head>-<variant>.
task: rotate
method: ours
methods:
  # tiny: the Gaussian head (the diffusion head does not train in 600 CPU steps: val EPE above predicting no
  # motion); the ablations and paper presets set ours / direct back to diffusion, as the paper
  ours: {label: "Ours (estimator labels)", source: checkpoint, labeler: estimator, head: gaussian, variant: full}
  direct: {label: "General Flow (direct labels)", source: checkpoint, labeler: direct, head: gaussian, variant: full}
  oracle: {label: "Oracle labels + diffusion", source: checkpoint, labeler: oracle, head: diffusion, variant: full}
  gaussian: {label: "w/o Diffusion (Gaussian head)", source: checkpoint, labeler: estimator, head: gaussian, variant: full}
  no_masked_noise: {label: "w/o Diff. Masking", source: checkpoint, labeler: estimator, head: diffusion, variant: no_masked_noise}
  no_mask_aug: {label: "w/o Masking Data Aug.", source: checkpoint, labeler: estimator, head: diffusion, variant: no_mask_aug}
  ground_truth: {label: "Ground-truth field (loop upper bound)", source: ground_truth, labeler: none, head: none, variant: none}
out_dir: metrics/eval
episodes: 5                 # held-out episode seeds (sim.record.episode_seed(run.seed, "eval", task, i)),
first_episode: 0            # i = first_episode ..; the same episodes for every method; never a demo's layout
max_steps_factor: 1.5       # step limit = factor x the frames of the episode's demonstration
min_steps: 10
segmenter: sim              # masks of the task-relevant objects (label.object / label.target) from the simulator
sim_overrides: []           # e.g. ["distractors=3"] or ["appearance_seed=7"] (quoted): the generalisation conditions
policy_seed: 0
torch_threads: 1            # 0 = run.num_threads; batch-1 inference is fastest on one thread on a small CPU
control:
  gain: 2.0                 # speed vs the demos: commanded motion per step = T_o ** min(1, gain / policy horizon_frames)
                            # (2: the policies under-predict magnitudes, closed-loop action gain ~0.4 at 1)
  smoothing: 0.0            # EMA of the commanded twist over steps (0 = off)
  reference: measured       # measured | commanded: what T_a is applied to
  max_points: 1500
  min_points: 12
  ransac_iters: 64
  ransac_threshold_m: 0.003
  ransac_rel_threshold: 0.3       # inlier threshold = max(ransac_threshold_m, this x median predicted motion)
  min_inlier_frac: 0.2
video:
  episodes: 1               # rollout mp4s logged to MLflow
  arrow_step_px: 8
  arrow_gain: 5.0
  alpha: 0.5
  upscale: 3
