# Continuous CartPole from pixels with PPO; the reasons for each value: docs/configs.md#cartpole-continuous
algo: ppo
image_size: 64
frame_stack: 4
total_steps: 1000000   # the true state is level from 491k
num_envs: 64
num_evals: 20
eval_envs: 16
k_max: 4
beta: 100.0   # at 1 g reads the velocities poorly
last_action: true   # frames fix s_{t-1}; the marker gives the last push
lr: 3.0e-4
gamma: 0.99
max_grad_norm: 0.5
reward_scale: 1.0
conv: [[32, 8, 4], [64, 4, 2], [64, 3, 1]]
hidden: 256
cnn_dtype: bfloat16   # the CNN on tensor cores
state_scale: [1.0, 1.5, 0.1, 1.5]   # x, x_dot, theta, theta_dot
rollout_len: 32
epochs: 4
minibatches: 4
gae_lambda: 0.95
clip: 0.2
ent_coef: 0.0
vf_coef: 0.5
