# A learned pursuer (pebs-train): in pebs-train it learns unless frozen; in pebs-eval it is
# loaded from a checkpoint dir, a run dir or an exported player, its algorithm read from it.
_target_: pebs.baselines.learned.LearnedPlayer
name: learned
algo: null                  # train: its algorithm (a conf/algo name); null: the algo group's (algo=...)
params: {}                  # train: hyper-parameters over its algorithm's, e.g. +pursuer.params.hidden=128
checkpoint: null            # checkpoint dir, pebs-train run dir or pebs-export player (eval: required; train: initial weights from a run, or a frozen side's player)
frozen: false               # train: act but do not learn (the expert schedule's fixed opponent)
deterministic: false        # eval: sample the policy as in training (true: act with the mean action)
action_repeat: null         # eval: moves per decision; null: the run's train.play_action_repeat, else the env.action_repeat it was trained with
steering: null              # eval: how its target point is played: straight | geodesic (a waypoint walked to along the shortest path); null: the run's train.play_steering
