# Root of the Hydra composition. DVC composes this same file into params.yaml (`dvc exp run`);
# `python -m motionfield.config dump-params` regenerates the committed params.yaml.
# One group per component; presets in experiment/ (tiny is the default) override values across groups.
defaults:
  - _self_
  - run: default
  - pipeline: default
  - simgen: default
  - sim: default
  - demos: default
  - waving: default
  - estimator: default
  - label: default
  - eval_estimator: default
  - policy: default
  - evaluate: default
  - report: default
  - experiment: tiny
