# Randomized lion's strategy pursuer (SPEC §5): random leaf-to-leaf search of the
# triangulation's dual tree, lion's strategy chase. Schema: pebs.baselines.pursuers.RLSPursuer.Params.
defaults:
  - rls_schema
  - _self_

_target_: pebs.baselines.pursuers.RLSPursuer
name: rls
n_headings: 32              # headings simulated when a straight step cannot follow the path (count)
lost_patience: 10           # on_lost=last_seen: extra steps allowed for the walk to the last seen position (steps)
stuck_steps: 3              # observations without moving before a search round is redrawn (steps)
path_samples: 16            # points of the lion's path tried when a corner blocks the straight step (count)
on_lost: search             # after losing sight: search (new round from here) | nearest_leaf | last_seen (docs/players.md: RLS calibration)
sight: line_of_sight        # what it chases: line_of_sight | observation (the flag; chases from t = 0 under full visibility)
