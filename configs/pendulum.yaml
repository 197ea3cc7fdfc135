# Pendulum-v1 from pixels with PPO; the reasons for each value: docs/configs.md#pendulum
algo: ppo
image_size: 64
frame_stack: 4
total_steps: 500000   # every method's mean -323 to -219 by 250k
num_envs: 64
num_evals: 20
eval_envs: 16
k_max: 4
beta: 1.0
lr: 3.0e-4
gamma: 0.95
max_grad_norm: 0.5
reward_scale: 0.1
conv: [[32, 8, 4], [64, 4, 2], [64, 3, 1]]
hidden: 256
cnn_dtype: bfloat16   # the CNN on tensor cores
state_scale: [1.0, 1.0, 4.0]   # cos, sin, theta_dot
rollout_len: 32
epochs: 3   # 339k env steps/s against 272k with 4, similar returns
minibatches: 4
gae_lambda: 0.95
clip: 0.2
ent_coef: 0.0
vf_coef: 0.5
