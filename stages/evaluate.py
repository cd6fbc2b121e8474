"""Stage ``evaluate``: closed-loop rollouts of one method's policy on one task -> ``metrics/eval/<task>/<method>.json``
(see motionfield.evaluation.pipeline)."""
from motionfield.stage import stage_main
from motionfield.evaluation.pipeline import run

if __name__ == "__main__":
    stage_main("evaluate", run)
