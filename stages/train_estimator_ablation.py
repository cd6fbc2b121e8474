"""Stage ``train_estimator_ablation``: the intrinsics-map ablation (paper Fig. 6 middle), one estimator per
``eval_estimator.ablation.variants`` entry -> ``models/estimator_ablation/<variant>/``
(see motionfield.estimator.pipeline.run_ablation).

The same models as a hydra multirun of the training stage:
``python -m stages.train_estimator -m estimator.intrinsics_map=full,coords,inv_focal,none
estimator.norm.flow_scaling=pixels estimator.norm.motion_base=none``.
"""
from motionfield.estimator.pipeline import run_ablation
from motionfield.stage import stage_main

if __name__ == "__main__":
    stage_main("train_estimator_ablation", run_ablation)
