# IPPO: independent PPO, one Gaussian actor and one critic per player on the observation vector,
# learning from the last rollout only (on-policy; schema: pebs.losses.ippo.IPPOLearner.Params).
# train.updates_per_epoch minibatches of train.batch_size decisions per rollout; no replay buffer.
defaults:
  - ippo_schema
  - _self_

name: ippo
hidden: 256                 # actor / critic MLP width
gamma: 0.99                 # discount per decision
lmbda: 0.95                 # GAE's lambda
clip_epsilon: 0.2           # PPO's ratio clip
entropy_coeff: 1.0e-3       # weight of the entropy bonus
critic_coeff: 1.0           # weight of the value loss
lr: 3.0e-4                  # Adam learning rate, actor and critic
max_grad_norm: 1.0          # gradient clipping (global norm)
imitation_weight: 0.0       # behaviour cloning of the scripted experts' actions (needs train.expert_share > 0)
