"""Closed-loop evaluation of the motion-field policies in the simulated world (stage ``evaluate``) and the
summary report (stage ``report``). The loop: ``motionfield.evaluation.closed_loop``; the stages'
``run(cfg, ctx)``: ``motionfield.evaluation.pipeline`` and ``motionfield.evaluation.report``."""
