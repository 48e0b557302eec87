# SAC-PEBS with memory (beyond the paper): the PEBS belief (encoder, decoder, renderer, belief
# image loss, as sac_pebs) and the observation into a GRU (as sac_cnn_rnn); the actor and critics
# read the GRU memory and the observation (schema: pebs.losses.sac_pebs_rnn.SACPEBSRNNLearner.Params).
defaults:
  - sac_pebs_rnn_schema
  - _self_

name: sac_pebs_rnn
rnn_hidden: 128             # GRU state size
sequence_length: 16         # decisions per sampled slice, burn-in included (at most an episode's decisions)
burn_in: 4                  # first decisions of a mid-episode slice that only warm the GRU state up (no loss)
rnn_lr: 3.0e-4              # Adam learning rate, GRU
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
rl_into_belief: false       # true: the SAC losses also train the belief encoder (the GRU reads the belief with its graph)
belief_mask_free: true      # rendered belief times the free space I(W); see pebs.modules.belief.FreeSpaceMask
imitation_weight: 0.0       # behaviour cloning of the scripted experts' actions (needs train.expert_share > 0)
imitation_into_belief: true # the cloning gradient also trains the belief encoder, through the GRU (so the belief sees walls)
actor_relative: false       # true: the policy's target is centred on the own position (action still absolute)
policy_components: 1        # the policy's TanhNormals: K > 1 a mixture holding K candidate targets (deterministic: the heaviest)
