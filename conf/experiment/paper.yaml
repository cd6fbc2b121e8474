# @package _global_
# Preset "paper": the paper's settings (appendix A), sized for GPUs.
run:
  preset: paper
