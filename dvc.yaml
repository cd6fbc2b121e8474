# The pipeline. Each stage is a thin Hydra app in stages/ over the library in src/motionfield/;
# under DVC it reads the committed params.yaml (`--config-dir . --config-name params`).
# `dvc exp run -S key=value` recomposes params.yaml from conf/ (Hydra composition, see .dvc/config).
stages:
  simgen:
    cmd: python -m stages.simgen --config-dir . --config-name params
    deps:
      - stages/simgen.py
      - src/motionfield/simgen
      - src/motionfield/geometry
      - src/motionfield/io.py
    params:
      - run.seed
      - simgen
    outs:
      - data/simgen
  record_demos:             # human-hand demonstrations, one stage per task
    matrix:
      task: ${pipeline.tasks}
    cmd: python -m stages.record_demos --config-dir . --config-name params demos.task=${item.task}
    deps:
      - stages/record_demos.py
      - src/motionfield/sim
      - src/motionfield/video
      - src/motionfield/geometry
      - src/motionfield/media.py
      - src/motionfield/io.py
    params:
      - run.seed
      - sim
      - demos
    outs:
      - data/demos/${item.task}
  record_waving:            # the robot waves random objects: the estimator's real-world-like test set
    cmd: python -m stages.record_waving --config-dir . --config-name params
    deps:
      - stages/record_waving.py
      - src/motionfield/sim
      - src/motionfield/simgen/objects.py
      - src/motionfield/video
      - src/motionfield/geometry
      - src/motionfield/media.py
      - src/motionfield/io.py
    params:
      - run.seed
      - sim
      - waving
    outs:
      - data/waving
  train_estimator:
    cmd: python -m stages.train_estimator --config-dir . --config-name params
    deps:
      - stages/train_estimator.py
      - src/motionfield/estimator
      - src/motionfield/geometry
      - src/motionfield/simgen/shards.py
      - src/motionfield/io.py
      - data/simgen
    params:
      - run.seed
      - estimator
    outs:
      - models/estimator
  train_estimator_ablation:   # intrinsics-map ablation (paper Fig. 6 middle): one model per pipeline.imaps entry
    # (none in the tiny preset; see conf/experiment/ablations.yaml), same budget, the paper's parameterisation
    cmd: python -m stages.train_estimator_ablation --config-dir . --config-name params
    deps:
      - stages/train_estimator_ablation.py
      - src/motionfield/estimator
      - src/motionfield/geometry
      - src/motionfield/simgen/shards.py
      - src/motionfield/io.py
      - data/simgen
    params:
      - run.seed
      - estimator
      - eval_estimator.ablation
    outs:
      - models/estimator_ablation
  eval_estimator:
    cmd: python -m stages.eval_estimator --config-dir . --config-name params
    deps:
      - stages/eval_estimator.py
      - src/motionfield/evaluation/estimator_eval.py
      - src/motionfield/evaluation/estimator_plots.py
      - src/motionfield/evaluation/estimator_config.py
      - src/motionfield/label
      - src/motionfield/estimator
      - src/motionfield/geometry
      - src/motionfield/video
      - src/motionfield/simgen/shards.py
      - src/motionfield/media.py
      - src/motionfield/io.py
      - data/simgen
      - data/waving
      - models/estimator
      - models/estimator_ablation   # one model per pipeline.imaps entry (maybe none)
    params:
      - run.seed
      - eval_estimator
    metrics:
      - metrics/estimator.json:
          cache: false
    outs:
      - metrics/estimator_plots:
          cache: false
  label:
    matrix:
      task: ${pipeline.tasks}
      labeler: ${pipeline.labelers}
    cmd: >-
      python -m stages.label --config-dir . --config-name params
      label.task=${item.task} label.labeler.name=${item.labeler}
    deps:
      - stages/label.py
      - src/motionfield/label
      - src/motionfield/video
      - src/motionfield/geometry
      - src/motionfield/estimator
      - src/motionfield/media.py
      - src/motionfield/io.py
      - data/demos/${item.task}
      - models/estimator
    params:
      - run.seed
      - label
    outs:
      - data/labels/${item.task}/${item.labeler}
  train_policy:   # one policy per task x pipeline.policies entry (labeler x head x variant; paper sec. 4, 5.2)
    matrix:
      task: ${pipeline.tasks}
      policy: ${pipeline.policies}
    cmd: >-
      python -m stages.train_policy --config-dir . --config-name params
      policy.task=${item.task} policy.labeler=${item.policy.labeler} policy.head=${item.policy.head}
      policy.variant=${item.policy.variant}
    deps:
      - stages/train_policy.py
      - src/motionfield/policy
      - src/motionfield/estimator/unet.py
      - src/motionfield/estimator/config.py
      - src/motionfield/train_utils.py
      - src/motionfield/geometry
      - src/motionfield/label/dataset.py
      - src/motionfield/label/registry.py
      - src/motionfield/media.py
      - src/motionfield/io.py
      - data/labels/${item.task}/${item.policy.labeler}
    params:
      - run.seed
      - policy
    outs:
      - models/policy/${item.task}/${item.policy.labeler}/${item.policy.head}-${item.policy.variant}
  evaluate:   # closed-loop rollouts (paper Fig. 6 right, Table 2): one metrics file per task x method
    matrix:
      task: ${pipeline.tasks}
      method: ${pipeline.methods}
    cmd: >-
      python -m stages.evaluate --config-dir . --config-name params
      evaluate.task=${item.task} evaluate.method=${item.method}
    deps:
      - stages/evaluate.py
      - src/motionfield/evaluation/closed_loop.py
      - src/motionfield/evaluation/config.py
      - src/motionfield/evaluation/pipeline.py
      - src/motionfield/evaluation/reference.py
      - src/motionfield/evaluation/render.py
      - src/motionfield/evaluation/stats.py
      - src/motionfield/sim
      - src/motionfield/policy
      - src/motionfield/estimator/unet.py
      - src/motionfield/estimator/config.py
      - src/motionfield/label/overlay.py
      - src/motionfield/label/registry.py
      - src/motionfield/label/dataset.py
      - src/motionfield/geometry
      - src/motionfield/video
      - src/motionfield/media.py
      - src/motionfield/train_utils.py
      - src/motionfield/io.py
      - models/policy/${item.task}    # the method's policy lies below (evaluate.methods -> policy.model_dir)
    params:
      - run.seed
      - run.device
      - sim
      - evaluate
      - label.object
      - label.target
      - policy.out_dir
      - policy.variants
      - demos.num_demos
      - demos.max_retries
    metrics:
      - metrics/eval/${item.task}/${item.method}.json:
          cache: false
  report:                   # summary tables + plots of every evaluation (+ the estimator evaluation)
    cmd: python -m stages.report --config-dir . --config-name params
    deps:
      - stages/report.py
      - src/motionfield/evaluation/report.py
      - src/motionfield/evaluation/config.py
      - src/motionfield/evaluation/stats.py
      - src/motionfield/io.py
      - metrics/eval
      - metrics/estimator.json
      - metrics/estimator_plots
    params:
      - run.preset
      - report
    outs:
      - reports/summary.md:
          cache: false
      - reports/plots:
          cache: false
    metrics:
      - metrics/summary.json:
          cache: false
plots:   # `dvc plots show` (eval_estimator)
  - estimator robustness, translation MSE (mm^2) vs injected depth noise std (mm):
      template: linear
      x: std_mm
      y:
        metrics/estimator_plots/robustness.csv: [direct_translation_mse, estimator_translation_mse]
  - estimator robustness, rotation error vs injected depth noise std (mm):
      template: linear
      x: std_mm
      y:
        metrics/estimator_plots/robustness.csv: [direct_rotation_fro, estimator_rotation_fro]
  - estimator vs direct, waving set translation MSE (mm^2, gripper frame):
      template: bar_horizontal
      x:
        metrics/estimator_plots/waving_errors.csv: translation_mse
      y:
        metrics/estimator_plots/waving_errors.csv: method
  - estimator vs direct, waving set rotation error (||R - R_gt||_F):
      template: bar_horizontal
      x:
        metrics/estimator_plots/waving_errors.csv: rotation_fro
      y:
        metrics/estimator_plots/waving_errors.csv: method
  - metrics/estimator_plots/errors.png
  - metrics/estimator_plots/robustness.png
  - metrics/estimator_plots/ablation.png
  - metrics/estimator_plots/side_by_side.png
  - reports/plots/success.png     # report: success per task and method (Wilson 95% whiskers)
  - reports/plots/ablation.png    # report: policy ablation on the fine-grained tasks
