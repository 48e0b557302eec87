# @package _global_
# The two-step schedule at the pebs_quick budget (CPU, 64x64, 200 epochs in all: 50 + 50 + 100).
#   pebs-train experiment=pebs_two_step_quick
defaults:
  - pebs_quick
  - pebs_two_step
