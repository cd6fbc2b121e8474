"""Stage ``eval_estimator``: the estimator vs the direct method on the synthetic test split and the waving set
-> ``metrics/estimator.json`` + plots (see motionfield.evaluation.estimator_eval)."""
from motionfield.stage import stage_main
from motionfield.evaluation.estimator_eval import run

if __name__ == "__main__":
    stage_main("eval_estimator", run)
