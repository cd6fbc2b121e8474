"""Labeling human RGBD videos: segmenters, point trackers, labelers (direct, oracle, estimator), the dataset.

Import the submodules you need (``motionfield.label.trackers``, ``.segmenters``, ``.labelers``, ``.lifting``,
``.sampling``, ``.dataset``); this package imports nothing heavy by itself.
"""
