# MountainCar-v0 from pixels with DDQN; the reasons for each value: docs/configs.md#mountaincar
algo: ddqn
image_size: 64
frame_stack: 4
total_steps: 300000
num_envs: 32
num_evals: 20
eval_envs: 16
k_max: 4
beta: 1000.0   # g's MSE 9.7e-5 against 3.4e-4 at 100
lr: 1.0e-3
gamma: 0.98
max_grad_norm: 10.0
conv: [[32, 8, 4], [64, 4, 2], [64, 3, 1]]
hidden: 256
cnn_dtype: bfloat16   # the CNN on tensor cores
state_scale: [0.5, 0.035]   # position, velocity: g predicts s / state_scale
buffer_size: 10000
batch_size: 128
learning_starts: 1000
train_every: 1
target_every: 600
eps_start: 1.0
eps_end: 0.05
eps_decay_steps: 50000
eps_duration_max: 100   # ez-greedy: a random action is held n <= 100 steps, P(n) ~ n^-1.5
eps_duration_mu: 1.5
