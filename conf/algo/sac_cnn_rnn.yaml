# SAC on a GRU memory of PEBS's CNN features and the observation (TorchRL's GRUModule; the
# env carries its hidden state, reset at each episode's start). Replay samples slices of one
# trajectory with a burn-in (schema: pebs.losses.sac_recurrent.SACCNNRNNLearner.Params).
defaults:
  - sac_cnn_rnn_schema
  - _self_

name: sac_cnn_rnn
rnn_hidden: 128             # GRU state size
sequence_length: 16         # decisions per sampled slice, burn-in included (at most an episode's decisions)
burn_in: 4                  # first decisions of a mid-episode slice that only warm the GRU state up (no loss)
feature_dim: 128            # CNN feature vector size (PEBS's belief_dim)
encoder_channels: 32        # conv channels of the 4-layer encoder
encoder_lr: 3.0e-4          # Adam learning rate, encoder and GRU
hidden: 256                 # actor / critic MLP width
gamma: 0.99                 # discount per decision
tau: 0.005                  # target-network soft-update rate
actor_lr: 3.0e-4            # Adam learning rate, actor
critic_lr: 3.0e-4           # Adam learning rate, twin critics
alpha_lr: 3.0e-4            # Adam learning rate, SAC temperature
alpha_init: 0.01            # initial SAC temperature; small because rewards per step are ~1/T (docs/algorithms.md)
max_grad_norm: 10.0         # gradient clipping (global norm)
imitation_weight: 0.0       # behaviour cloning of the scripted experts' actions (needs train.expert_share > 0)
actor_relative: false       # true: the policy's target is centred on the own position (action still absolute)
policy_components: 1        # the policy's TanhNormals: K > 1 a mixture holding K candidate targets (deterministic: the heaviest)
