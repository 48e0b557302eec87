# SAC-PEBS with the map's viewpoints (beyond the paper; schema:
# pebs.losses.sac_pebs_viewpoints.SACPEBSViewpointsLearner.Params): sac_pebs, its actor and critics
# also reading the n_viewpoints viewpoints that clear most of the player's own contaminated
# region per move (pebs.envs.observations.ViewpointInputs: the step towards each, what it clears, how far).
defaults:
  - sac_pebs_viewpoints_schema
  - _self_

name: sac_pebs_viewpoints
n_viewpoints: 8             # viewpoints the policy reads, best first by pixels of C cleared per move
round_memory: false         # true: also remember what this round cleared (RoundMemory) and read what of each view it never cleared
belief_dim: 128             # belief vector size
n_points: 32                # decoded points N
encoder_channels: 32        # conv channels of the 4-layer encoder
hidden: 256                 # actor / critic MLP width
gamma: 0.99                 # discount per decision
tau: 0.005                  # target-network soft-update rate
actor_lr: 3.0e-4            # Adam learning rate, actor
critic_lr: 3.0e-4           # Adam learning rate, twin critics
alpha_lr: 3.0e-4            # Adam learning rate, SAC temperature
belief_lr: 3.0e-4           # Adam learning rate, belief encoder + decoder
belief_loss_weight: 1.0     # weight of the belief image loss (BCE)
alpha_init: 0.01            # initial SAC temperature; small because rewards per step are ~1/T (docs/algorithms.md)
max_grad_norm: 10.0         # gradient clipping (global norm)
rl_into_belief: false       # true: the critic loss also trains the belief encoder
belief_mask_free: true      # rendered belief times the free space I(W); see pebs.modules.belief.FreeSpaceMask
imitation_weight: 0.0       # behaviour cloning of the scripted experts' actions (needs train.expert_share > 0)
imitation_into_belief: true # the cloning gradient also trains the belief encoder (so the belief sees walls)
actor_relative: false       # true: the policy's target is centred on the own position (action still absolute)
policy_components: 1        # the policy's TanhNormals: K > 1 a mixture holding K candidate targets (deterministic: the heaviest)
