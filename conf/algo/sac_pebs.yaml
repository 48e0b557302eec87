# SAC-PEBS (schema: pebs.config.AlgoConfig): belief encoder/decoder/renderer + SAC per player.
defaults:
  - algo_schema
  - _self_

_target_: pebs.losses.sac_pebs.SACPEBSLearner
name: sac_pebs
belief_dim: 128             # belief vector size
n_points: 32                # decoded points N
encoder_channels: 32        # conv channels of the 4-layer encoder
hidden: 256                 # actor / critic MLP width
gamma: 0.99                 # discount per step
tau: 0.005                  # target-network soft-update rate
actor_lr: 3.0e-4            # Adam learning rate, actor
critic_lr: 3.0e-4           # Adam learning rate, twin critics
alpha_lr: 3.0e-4            # Adam learning rate, SAC temperature
belief_lr: 3.0e-4           # Adam learning rate, belief encoder + decoder
belief_loss_weight: 1.0     # weight of the belief image loss (BCE)
alpha_init: 0.2             # initial SAC temperature
max_grad_norm: 10.0         # gradient clipping (global norm)
rl_into_belief: false       # true: the critic loss also trains the belief encoder
