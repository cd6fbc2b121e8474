"""Stage ``label``: RGBD videos of a task -> labeled motion fields ``data/labels/<task>/<labeler>/``
(see motionfield.label.pipeline)."""
from motionfield.stage import stage_main
from motionfield.label.pipeline import run

if __name__ == "__main__":
    stage_main("label", run)
