# SAC on the observation plus M points sampled from the own contaminated region, redrawn at
# every replay sample (schema: pebs.losses.sac_baselines.SACMLPSamplingLearner.Params).
defaults:
  - sac_mlp_sampling_schema
  - _self_

name: sac_mlp_sampling
n_samples: 32               # points M drawn from the contaminated region per state (count)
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
