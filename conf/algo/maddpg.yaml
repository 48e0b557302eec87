# MADDPG: one learner for both players, decentralised deterministic actors (own image and
# observation), a centralised critic per player on the true state, both observations and
# both actions; Gaussian exploration noise annealed over training, off in evaluation
# (schema: pebs.losses.maddpg.MADDPGLearner.Params). Needs pursuer=learned evader=learned.
defaults:
  - maddpg_schema
  - _self_

name: maddpg
encoder: cnn                # the actors' inputs: cnn (image + observation) | mlp (observation alone)
feature_dim: 128            # CNN feature vector size
encoder_channels: 32        # conv channels of the 4-layer encoder
hidden: 256                 # actor / critic MLP width
gamma: 0.99                 # discount per decision
tau: 0.005                  # target-network soft-update rate
actor_lr: 3.0e-4            # Adam learning rate, actors and their encoders
critic_lr: 3.0e-4           # Adam learning rate, critics
max_grad_norm: 10.0         # gradient clipping (global norm)
sigma_init: 0.3             # exploration noise std at the start (action units)
sigma_end: 0.05             # exploration noise std after the annealing
noise_annealing_steps: 100000  # env-steps over which the noise std anneals
imitation_weight: 0.0       # behaviour cloning of the scripted experts' actions (needs train.expert_share > 0)
