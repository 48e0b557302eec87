# @package _global_
# The two-step schedule at the pebs_paper scale (128x128, 800 epochs in all, device=cuda).
#   pebs-train experiment=pebs_two_step_paper
defaults:
  - pebs_paper
  - pebs_two_step
