# @package _global_
# The paper's two-step expert schedule (§VI-C) at the default scale, in one run dir:
# (1) the evader learns against expert_pursuer (RLS by default; the planner in
# pebs_two_step_quick, from pebs_quick), (2) a pursuer learns against it frozen, (3) both go on
# together; train.stage_shares splits train.epochs (docs/algorithms.md, "The two-step schedule").
#   pebs-train experiment=pebs_two_step [algo=sac_cnn]
#   pebs-train experiment=pebs_two_step resume=true hydra.run.dir=RUN    (continue in the stage it stopped in)
train:
  schedule: two_step        # the three stages in turn
  stage_shares: [0.25, 0.25, 0.5]  # evader vs expert_pursuer, pursuer vs frozen evader, together
