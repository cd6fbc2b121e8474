"""Stage ``report``: every evaluation's metrics -> ``reports/summary.md`` + ``metrics/summary.json``
(see motionfield.evaluation.report)."""
from motionfield.stage import stage_main
from motionfield.evaluation.report import run

if __name__ == "__main__":
    stage_main("report", run)
