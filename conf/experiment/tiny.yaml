# @package _global_
# Preset "tiny": the default; the whole DAG in ~20 minutes on a 2-core CPU.
run:
  preset: tiny
