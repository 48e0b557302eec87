# SAC on PEBS's 4-layer CNN features of the 3-channel image, no belief supervision: the
# critic's loss (and the cloning loss) train the encoder, not the actor's: with it, the critic
# diverged (schema: pebs.losses.sac_baselines.SACCNNLearner.Params; why: its docstring).
defaults:
  - sac_cnn_schema
  - _self_

name: sac_cnn
feature_dim: 128            # CNN feature vector size (PEBS's belief_dim)
encoder_channels: 32        # conv channels of the 4-layer encoder
encoder_lr: 3.0e-4          # Adam learning rate, encoder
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
