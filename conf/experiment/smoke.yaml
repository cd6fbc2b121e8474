# @package _global_
# Preset "smoke": seconds-scale, used by the tests (end-to-end DAG in a test).
run:
  preset: smoke
