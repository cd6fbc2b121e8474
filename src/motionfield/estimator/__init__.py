"""Phase I: the 3D motion field estimator (paper sec. 3.2, appendix A/B).

``config`` (typed config, group ``estimator``), ``augment`` (noise model), ``unet`` (the U-Net shared with the
policy), ``model`` (``MotionFieldEstimator``: scaling inside, ``predict`` / ``load``), ``data`` (augmented
dataset + sampler), ``train`` (loop, EMA, checkpoints, DDP), ``pipeline`` (the ``train_estimator`` stage),
``viz`` (pictures).
"""
